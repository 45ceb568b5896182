"""The paper's figures from ``experiments.Result``: Figs. 2-5 (measure, constraints,
velocities along the figure's direction) and Figs. 7-8 (the operator: one panel per
measure, the constraints, the base's twist, and a top view of the paths)."""

import numpy as np

from jaxcollab import bounds, presets

PHASES = "abcde"  # Fig. 7's phases, split at the operator's four instants
FONT = 9


def symbols(params) -> dict:
    """``{leaf: how a threshold line names it}`` (its ``symbol``, else its name)."""
    return {
        n: meta["symbol"] or n
        for g in params.groups().values()
        for n, meta in bounds.fields(g).items()
    }


def panel(ax, t, c, diag, flat, symbol):
    """One constraint's measure (``c.series`` of its labels) and its threshold lines."""
    series = c.series(diag.measures[c.name])
    names = [c.labels[k].split(" [")[0] for k in series]
    for j, (y, name) in enumerate(zip(series.values(), names)):
        ax.plot(t, y, color=("C0", "C3", "C1", "C2")[j % 4], label=name)
    for j, th in enumerate(c.thresholds):
        ax.axhline(flat[th], color="0.3", ls=("--", ":")[j % 2], lw=0.9, label=symbol[th])
    unit = next(iter(c.labels.values())).partition(" [")[2]
    ax.set_ylabel(", ".join(names) + (f" [{unit}" if unit else ""))


def _style(plt):
    plt.rcParams.update(
        {"font.size": FONT, "legend.fontsize": FONT - 1, "axes.titlesize": FONT + 1}
    )


def _events(ax, ev):
    for key, color, label in (
        ("t_activation", "k", "t_act"),
        ("t_deactivation_start", "g", "t_start"),
        ("t_deactivation_end", "r", "t_end"),
    ):
        if ev.get(key) is not None:
            ax.axvline(ev[key], color=color, ls="--", lw=0.8, label=label)


def _column(ax, r):
    """One IV-A figure (three panels) into ``ax`` (3,)."""
    preset = presets.get(r.name)
    d, tr, t = r.traj.out.diag, r.traj, r.t
    flat = {k: float(np.max(v)) for k, v in r.params.flat().items() if np.ndim(v) == 0}
    k = r.config.names.index(r.name)
    panel(ax[0], t, r.config.constraints[k], d, flat, symbols(r.params))
    ax[0].legend(loc="best")
    i = preset.direction
    sub = r.name[0]
    ax[1].plot(t, d.a_each[:, k, 0], color="C0", lw=1.5, label=f"a_{sub},vx")
    ax[1].plot(t, d.a_each[:, k, 1], color="C1", ls="-.", label=f"a_{sub},vy")
    ax[1].plot(t, d.a_each[:, k, 5], color="C2", ls=":", lw=1.5, label=f"a_{sub},ωz")
    _events(ax[1], r.events)
    ax[1].set_ylim(-0.05, 1.05)
    ax[1].set_ylabel("constraints a [-]")
    ax[1].legend(loc="lower left", ncol=2)
    unit = "rad/s" if i == 5 else "m/s"
    comp = "ωz" if i == 5 else "vx"
    ax[2].plot(t, d.xdot[:, i], color="k", label=comp)
    ax[2].plot(t, d.xdot_arm[:, i], color="C0", label=f"{comp} arm")
    ax[2].plot(t, tr.base_cmd[:, 2 if i == 5 else 0], color="C3", label=f"{comp} base")
    ax[2].set_ylabel(f"velocity {comp} [{unit}]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="lower left")
    ax[0].set_title(
        f'deactivation start "{r.config.deactivation_start}"'
        + (" (default)" if r.config.deactivation_start == "real" else " (extension)")
    )


def plot(result, path, extension=None):
    """Write the figure of ``result`` (and ``extension`` beside it) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _style(plt)
    if result.name == "operator":
        fig = _operator(plt, result)
    else:
        cols = [result] + ([extension] if extension is not None else [])
        fig, ax = plt.subplots(
            3, len(cols), sharex=True, figsize=(6.5 * len(cols), 7.5), squeeze=False
        )
        for j, r in enumerate(cols):
            _column(ax[:, j], r)
        for j in range(1, len(cols)):  # the same scales side by side
            for i in range(3):
                ax[i, j].sharey(ax[i, 0])
        preset = presets.get(result.name)
        fig.suptitle(
            f"{preset.section} {result.name} ({preset.figure}), {result.plant} plant, "
            f"C = {{{', '.join(result.config.names)}}}"
        )
        fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _operator(plt, r):
    d, tr, t = r.traj.out.diag, r.traj, r.t
    flat = {k: float(np.max(v)) for k, v in r.params.flat().items() if np.ndim(v) == 0}
    fig = plt.figure(figsize=(14, 12))
    grid = fig.add_gridspec(7, 2, width_ratios=(1.6, 1))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in range(1, 7)]
    bounds = [0.0] + [r.instants.get(k) for k in presets.get("operator").paper_instants]
    bounds = [b for b in bounds if b is not None] + [float(t[-1])]
    for ax, c in zip(axes, r.config.constraints):  # one panel per constraint (four)
        panel(ax, t, c, d, flat, symbols(r.params))
        ax.legend(loc="upper right", ncol=3)
    if axes[2].get_ylim()[1] > 0.6:
        axes[2].set_ylim(-0.02, 0.6)  # the band near the base body, not the far field
    ax = axes[4]
    for (i, lab), ls in zip(((0, "a_vx"), (1, "a_vy"), (5, "a_ωz")), ("-", "-.", ":")):
        ax.plot(t, tr.out.a[:, i], ls=ls, lw=1.3, label=lab)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("constraints a [-]")
    ax.legend(loc="lower left", ncol=3)
    axes[5].plot(t, tr.base_cmd[:, 0], label="vx base")
    axes[5].plot(t, tr.base_cmd[:, 1], label="vy base")
    axes[5].set_ylabel("base [m/s]")
    axes[5].legend(loc="lower left", ncol=2)
    axes[6].plot(t, tr.base_cmd[:, 2], color="C2", label="ωz base")
    axes[6].set_ylabel("base ωz [rad/s]")
    axes[6].set_xlabel("time [s]")
    axes[6].legend(loc="lower left")
    for ax in axes:
        for b in bounds[1:-1]:
            ax.axvline(b, color="0.5", lw=0.7, ls="--")
    for x0, x1, ph in zip(bounds[:-1], bounds[1:], PHASES):
        axes[0].text(
            (x0 + x1) / 2,
            1.02,
            ph,
            transform=axes[0].get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=FONT + 2,
            fontweight="bold",
        )
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)

    top = fig.add_subplot(grid[:, 1])
    base, tcp = tr.q_base, tr.p_tcp_world
    top.plot(base[:, 0], base[:, 1], color="C3", lw=1.5, label="base")
    top.plot(tcp[:, 0], tcp[:, 1], color="C0", lw=1.0, label="TCP")
    for x0, x1, ph in zip(bounds[:-1], bounds[1:], PHASES):
        i0, i1 = np.searchsorted(t, [x0, x1])
        i1 = min(i1, t.size - 1)
        mid = (i0 + i1) // 2
        top.plot(*tcp[i0, :2], "o", color="C0", ms=3)
        top.annotate(
            ph,
            tcp[mid, :2],
            xytext=(6, 6),
            textcoords="offset points",
            fontsize=FONT + 2,
            fontweight="bold",
            color="C0",
        )
        top.plot(*base[i0, :2], "s", color="C3", ms=3)
        c, s = np.cos(base[i0, 2]), np.sin(base[i0, 2])
        top.arrow(
            base[i0, 0],
            base[i0, 1],
            0.15 * c,
            0.15 * s,
            color="C3",
            width=0.004,
            length_includes_head=True,
        )
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("world x [m]")
    top.set_ylabel("world y [m]")
    top.set_title("top view (arrows: base heading\nat the start of each phase)")
    top.legend(loc="upper left")
    top.grid(alpha=0.3)
    fig.suptitle(
        f"IV-C operator (Figs. 7-8), {r.plant} plant, deactivation start "
        f'"{r.config.deactivation_start}", base command every '
        f"{presets.get('operator').base_period * 1e3:g} ms; phases a-e of Fig. 7"
    )
    fig.tight_layout()
    return fig

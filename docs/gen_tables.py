"""The tables of docs/method.md that the code owns, printed from the code.

    python docs/gen_tables.py           # print every table
    python docs/gen_tables.py --write   # replace them in docs/method.md

Each table sits in docs/method.md between ``<!-- NAME:start -->`` and
``<!-- NAME:end -->``; tests/test_docs.py regenerates them and fails where the document
disagrees with the code. The parameter values come from ``ControllerParams.paper``,
the constraint sets and deactivation rules from ``ControllerConfig.paper`` and the
scenarios from ``jaxcollab.presets``; the robot's limits from ``load_robot``.
"""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

import jaxcollab as jc
from jaxcollab import bounds, presets

METHOD = Path(__file__).resolve().parent / "method.md"

# The equation of each parameter leaf (its unit is declared on the leaf). A leaf missing
# here is an error: a new parameter must be documented before the table can be
# regenerated.
EQUATION = {
    "B": "(1)",
    "eps": "(9)",
    "lambda_max": "(9)",
    "m_min": "(15)",
    "m_th": "(15)",
    "alpha": "(14)",
    "d_min": "Alg. 1",
    "d_th": "Alg. 1",
    "radius": "Alg. 1",
    "axis_tol": "Alg. 1",
    "dtheta_th": "(17)",
    "dtheta_max": "(17)",
    "T_deact": "(21)",
}
AXES = ("vx", "vy", "vz", "wx", "wy", "wz")
SHORT = {"singularity": "s", "manipulability": "m", "distance": "d", "angular": "a"}


def _num(x):
    """A number as the tables print it: 6 significant digits, dtype round-off hidden."""
    return f"{float(x) + 0.0:.6g}"  # + 0.0: no "-0"


def _leaf(v):
    v = np.asarray(v)
    return ", ".join(_num(x) for x in v.ravel()) if v.ndim else _num(v)


def _group_of():
    """``{leaf: the constraint whose Params hold it}``; the core's leaves are absent (they
    act in every experiment)."""
    p = jc.ControllerParams.paper()
    return {f.name: g for g, v in p.constraints.items() for f in dataclasses.fields(v)}


def _scenario(preset):
    s = preset.scenario
    if isinstance(s, presets.Reference):
        unit = "m/s" if s.axis < 3 else "rad/s"
        return (
            f"reference twist {_num(s.speed)} {unit} on {AXES[s.axis]} of B from "
            f"{_num(s.t_start)} s, reversed at {_num(s.t_reverse)} s ({_num(s.ramp)} s ramps)"
        )
    g = s.gains
    return (
        f"simulated hand, {len(s.waypoints)} waypoints, {_num(s.ramp)} s moves; "
        f"{_num(g['stiffness'])} N/m, {_num(g['damping'])} N s/m, "
        f"{_num(g['rot_stiffness'])} N m/rad, {_num(g['rot_damping'])} N m s/rad"
    )


def params_table():
    """§10: per experiment, every parameter leaf and what else the preset fixes.

    A value in parentheses does not act in that experiment: its constraint is not in
    C, or (for B) the scenario applies no wrench.
    """
    group_of = _group_of()
    names = presets.NAMES
    head = [presets.get(n) for n in names]
    cols = [f"`{p.name}` ({p.section}, {p.figure})" for p in head]
    rows = [
        "| | unit | Eq. | " + " | ".join(cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    configs = {n: jc.ControllerConfig.paper(n) for n in names}
    flats = {n: jc.ControllerParams.paper(n).flat() for n in names}
    leaves = list(flats[names[0]])
    missing = [k for k in leaves if k not in EQUATION]
    if missing:
        raise KeyError(f"document the equation of {missing} in docs/gen_tables.py")
    units = {
        k: m["unit"]
        for g in jc.ControllerParams.paper().groups().values()
        for k, m in bounds.fields(g).items()
    }
    for leaf in leaves:
        unit, eq = units[leaf].replace("-", "–"), EQUATION[leaf]
        cells = []
        for n, p in zip(names, head):
            text = _leaf(flats[n][leaf])
            served = group_of.get(leaf)
            idle = (served is not None and served not in configs[n].names) or (
                leaf == "B" and isinstance(p.scenario, presets.Reference)
            )
            cells.append(f"({text})" if idle else text)
        rows.append(f"| `{leaf}` | {unit} | {eq} | " + " | ".join(cells) + " |")

    rows += [
        "",
        "| experiment | C, Eq. (22) | `deactivation_start`, Eq. (21) | scenario | duration [s] "
        "| start pose q0 [deg] | base command period [ms] | instants the paper reports [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n, p in zip(names, head):
        c = configs[n]
        q0 = "keyframe `home`" if p.q0 is None else ", ".join(_num(math.degrees(x)) for x in p.q0)
        instants = "; ".join(f"`{k}` {_num(v)}" for k, v in p.paper_instants.items()) or "none"
        cells = [
            f"`{n}`",
            "{" + ", ".join(SHORT[k] for k in c.names) + "}",
            f'"{c.deactivation_start}"',
            _scenario(p),
            _num(p.duration),
            q0,
            _num(1e3 * p.base_period),
            instants,
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def robot_table():
    """§11: the bundled reference robot's joints, limits and constraint objects."""
    robot = jc.load_robot(jc.models.path(jc.models.DEFAULT))
    rows = ["| joint | lower [deg] | upper [deg] | velocity limit [deg/s] |", "|---|---|---|---|"]
    for name, lo, hi, lim, v in zip(
        robot.joint_names,
        np.asarray(robot.q_lo),
        np.asarray(robot.q_hi),
        np.asarray(robot.limited),
        np.asarray(robot.qdot_max),
    ):
        bounds = (_num(math.degrees(lo)), _num(math.degrees(hi))) if lim else ("–", "–")
        rows.append(f"| `{name}` | {bounds[0]} | {bounds[1]} | {_num(math.degrees(v))} |")
    vx, vy, wz = (float(x) for x in np.asarray(robot.base_vel_max))
    rows += [
        "",
        f"Base joints `{'`, `'.join(robot.base_joint_names)}`; velocity limits "
        f"{_num(vx)} m/s, {_num(vy)} m/s (world x, y slides) and {_num(wz)} rad/s (yaw).",
        "",
        "| constraint object | frame | shape |",
        "|---|---|---|",
    ]
    for name, o in zip(robot.object_names, robot.objects):
        if isinstance(o, jc.geometry.Box):
            shape = (
                f"box, centre ({_leaf(o.center)}) m, "
                f"size {' × '.join(_num(2 * h) for h in np.asarray(o.half_size))} m"
            )
        elif isinstance(o, jc.geometry.Sphere):
            shape = f"sphere, centre ({_leaf(o.center)}) m, radius {_num(o.radius)} m"
        elif isinstance(o, jc.geometry.Capsule):
            shape = f"capsule ({_leaf(o.p0)}) to ({_leaf(o.p1)}) m, radius {_num(o.radius)} m"
        else:
            shape = f"half-space, normal ({_leaf(o.normal)}), offset {_num(o.offset)} m"
        rows.append(f"| `{name}` | {o.frame} | {shape} |")
    return "\n".join(rows)


TABLES = {"params": params_table, "robot": robot_table}


def markers(name):
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def between(text, name):
    """The text between table ``name``'s markers (stripped), or None without them."""
    start, end = markers(name)
    if start not in text or end not in text:
        return None
    return text.split(start, 1)[1].split(end, 1)[0].strip()


def write(path=METHOD):
    text = path.read_text()
    for name, make in TABLES.items():
        old = between(text, name)
        if old is None:
            raise SystemExit(f"{path}: no {' / '.join(markers(name))} markers")
        start, end = markers(name)
        text = text.replace(
            f"{start}{text.split(start, 1)[1].split(end, 1)[0]}{end}", f"{start}\n{make()}\n{end}"
        )
    path.write_text(text)


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        write()
    else:
        for name, make in TABLES.items():
            print("\n".join(markers(name)[:1]) + "\n" + make() + "\n" + markers(name)[1] + "\n")

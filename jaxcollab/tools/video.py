"""Offscreen videos of rollouts (``mujoco.Renderer``) with the ``a`` values drawn on."""

import os
import sys
from pathlib import Path

import mujoco
import numpy as np

from jaxcollab import mjcf
from jaxcollab.errors import InvalidConfig, RendererUnavailable
from jaxcollab.robot import load_robot

A_AXES = {"a_vx": 0, "a_vy": 1, "a_wz": 5}  # the directions Eq. (6) splits
_BACKENDS = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}


def _try(width=8, height=8):
    r = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), height, width)
    r.close()


def gl_backend() -> str:
    """Make offscreen rendering work here, or raise :class:`RendererUnavailable`.

    ``MUJOCO_GL`` (read by MuJoCo when it is imported) is respected when set. Else,
    without a display, EGL then OSMesa are tried in this process: MuJoCo picked
    GLFW at import, which needs a display. Returns the backend's name.
    """
    from mujoco.rendering.classic import gl_context

    chosen = os.environ.get("MUJOCO_GL", "").lower()
    if chosen or os.environ.get("DISPLAY"):
        try:
            _try()
            return chosen or "glfw"
        except Exception as e:
            raise RendererUnavailable(
                f"MuJoCo cannot render with MUJOCO_GL={chosen or '(unset: glfw)'}: {e}"
            ) from e
    reasons = []
    for name, module in _BACKENDS.items():
        if "OpenGL" in sys.modules and os.environ.get("PYOPENGL_PLATFORM", name) != name:
            reasons.append(f"{name}: PyOpenGL was already loaded for another platform")
            continue
        try:
            gl_context.GLContext = __import__(module, fromlist=["GLContext"]).GLContext
            _try()
            os.environ["MUJOCO_GL"] = name  # for subprocesses, and the next call
            return name
        except Exception as e:  # ImportError, mujoco.FatalError, missing libraries
            reasons.append(f"{name}: {type(e).__name__}: {e}")
    raise RendererUnavailable(
        "no display and no headless OpenGL: install libegl1 and libgl1-mesa-dri (EGL) or "
        "libosmesa6 (OSMesa), or set MUJOCO_GL; tried " + "; ".join(reasons)
    )


def _font(size):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        return ImageFont.load_default()


def overlay(frame, t, a, active, ramping=()):
    """Draw the time, bars of ``a`` (a_vx, a_vy, a_wz) and the active constraints.

    Args:
        frame: (h, w, 3) uint8 image.
        t: time [s].
        a: (6,) merged values of Eq. (22).
        active: names of the constraints below 1 on a split direction.
        ramping: names of the constraints whose Eq. (21) ramp runs.

    Returns:
        A new (h, w, 3) uint8 image.
    """
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(img, "RGBA")
    h = img.height
    s = max(1, h // 240)  # scale with the frame
    font = _font(11 * s)
    x0, y0, bar = 8 * s, 8 * s, 90 * s
    draw.rectangle([0, 0, x0 + bar + 70 * s, y0 + 62 * s], fill=(0, 0, 0, 140))
    draw.text((x0, y0), f"t = {t:5.2f} s", fill="white", font=font)
    for i, (name, k) in enumerate(A_AXES.items()):
        y = y0 + (14 + 13 * i) * s
        v = float(np.clip(a[k], 0, 1))
        color = (80, 200, 120) if v > 0.999 else (240, 170, 40) if v > 0.01 else (230, 60, 60)
        draw.text((x0, y), name, fill="white", font=font)
        bx = x0 + 34 * s
        draw.rectangle([bx, y + 2 * s, bx + bar, y + 10 * s], outline=(200, 200, 200))
        draw.rectangle([bx, y + 2 * s, bx + round(v * bar), y + 10 * s], fill=color)
        draw.text((bx + bar + 4 * s, y), f"{v:.2f}", fill="white", font=font)
    text = "active: " + (", ".join(active) if active else "none (arm only)")
    if len(ramping):
        text += "; releasing: " + ", ".join(ramping)
    draw.rectangle([0, h - 18 * s, img.width, h], fill=(0, 0, 0, 140))
    draw.text((x0, h - 16 * s), text, fill="white", font=font)
    return np.asarray(img)


def frames(result, model, *, fps=25, speed=1.0, size=(480, 360), targets=None):
    """Yield the rollout's frames with the overlay, ``speed`` x real time.

    Args:
        result: an ``experiments.Result`` (``q``, ``q_base``, ``a``, ``a_each``).
        model: the ``MjModel`` (or path) the rollout's robot was loaded from.
        fps: frames per second of the video.
        speed: simulated seconds per second of video.
        size: (width, height) [px].
        targets: optional (n, 3) world points (the hand's target) drawn as a sphere.
    """
    m = model if isinstance(model, mujoco.MjModel) else mujoco.MjModel.from_xml_path(str(model))
    robot = load_robot(m)
    at = mjcf.bind(m, robot, "the video", actuators=False)
    d = at.reset(m, mujoco.MjData(m))
    arm, base = at.arm_qpos, at.base_qpos
    m = _fast_visuals(m)
    tr, names = result.traj, result.config.names
    step = max(1, int(round(speed / fps / result.config.ts)))
    # A still camera over the whole path, so that the base is seen to move.
    ends = np.concatenate([tr.p_tcp_world, np.c_[tr.q_base[:, :2], tr.p_tcp_world[:, 2]]])
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = 0.5 * (lo + hi) * (1, 1, 0.85)
    cam.distance = 2.2 + 1.2 * np.linalg.norm(hi[:2] - lo[:2])
    cam.azimuth, cam.elevation = 135.0, -22.0
    with mujoco.Renderer(m, size[1], size[0]) as renderer:
        for i in range(0, len(result.t), step):
            d.qpos[arm], d.qpos[base] = tr.q[i], tr.q_base[i]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, cam)
            if targets is not None:
                _sphere(renderer.scene, targets[i], 0.04, (0.1, 1.0, 0.2, 1.0))
            a_each = tr.out.diag.a_each[i][:, list(A_AXES.values())]
            ramps = tr.out.diag.ramping[i][:, list(A_AXES.values())].any(axis=1)
            active = [c for c, v in zip(names, a_each.min(axis=1)) if v < 1]
            ramping = [c for c, r in zip(names, ramps) if r]
            yield overlay(renderer.render(), result.t[i], tr.out.a[i], active, ramping)


def _fast_visuals(m):
    """A copy without shadows and reflections (5x faster in software OpenGL)."""
    import copy

    m = copy.copy(m)
    m.vis.quality.shadowsize = 0
    m.mat_reflectance[:] = 0
    return m


def _sphere(scene, pos, radius, rgba):
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_SPHERE,
        np.full(3, radius),
        np.asarray(pos, float),
        np.eye(3).ravel(),
        np.asarray(rgba, np.float32),
    )
    scene.ngeom += 1


def write(images, path, *, fps=25):
    """Write frames to ``path``: ``.mp4`` (H.264, PyAV) or ``.gif`` (Pillow)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        from PIL import Image

        pics = [Image.fromarray(f).quantize(64, method=Image.Quantize.MEDIANCUT) for f in images]
        pics[0].save(
            path, save_all=True, append_images=pics[1:], duration=1000 / fps, loop=0, optimize=True
        )
        return path
    if path.suffix != ".mp4":
        raise InvalidConfig(f"video path must end in .mp4 or .gif, got {path}")
    try:
        import av
    except ImportError as e:
        raise ImportError("MP4 needs PyAV: pip install 'jaxcollab[video]'") from e
    with av.open(str(path), "w") as out:
        stream = None
        for f in images:
            if stream is None:
                stream = out.add_stream("libx264", rate=fps, options={"crf": "23"})
                stream.height, stream.width = (
                    f.shape[0] - f.shape[0] % 2,
                    f.shape[1] - f.shape[1] % 2,
                )
                stream.pix_fmt = "yuv420p"
            f = f[: stream.height, : stream.width]  # H.264 wants even sizes
            out.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), "rgb24")))
        if stream is not None:
            out.mux(stream.encode())
    return path


def save(result, path, model, *, fps=25, speed=1.0, size=(480, 360), targets=None):
    """Render ``result`` offscreen and write it to ``path`` (.mp4 or .gif)."""
    gl_backend()
    return write(
        frames(result, model, fps=fps, speed=speed, size=size, targets=targets), path, fps=fps
    )


def save_experiment(result, path, *, model=None, **kwargs):
    """:func:`save` for ``experiments.run``'s result; the operator's hand target is
    drawn as a green sphere. ``model`` defaults to the bundled robot."""
    from jaxcollab.studies import experiments

    model = experiments.MODEL if model is None else model
    targets = None
    if result.name == "operator":
        duration = len(result.t) * result.config.ts
        scenario = experiments.setup("operator", model=model, duration=duration)[4]
        targets = np.asarray(scenario.target_pos)
    return save(result, path, model, targets=targets, **kwargs)

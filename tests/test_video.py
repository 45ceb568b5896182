"""Offscreen videos (video.py): frames of a rollout with the a values drawn on, MP4/GIF."""

import numpy as np
import pytest

from jaxcollab.studies import experiments
from jaxcollab.tools import video

from helpers import DTYPE


@pytest.fixture(scope="module")
def renderer():
    try:
        return video.gl_backend()
    except video.RendererUnavailable as e:
        pytest.skip(f"no offscreen renderer here: {e}")


def test_overlay_draws_the_a_values():
    frame = np.zeros((240, 320, 3), np.uint8)
    full = video.overlay(frame, 1.0, np.ones(6), [])
    half = video.overlay(frame, 1.0, np.array([0.5, 1, 1, 1, 1, 0.0]), ["singularity"])
    assert full.shape == frame.shape and full.dtype == np.uint8
    rows = {k: 8 + (14 + 13 * i) + 6 for i, k in enumerate(video.A_AXES)}  # bar centres
    bar = slice(8 + 34 + 1, 8 + 34 + 90)
    lit = lambda img, k: (img[rows[k], bar].max(axis=1) > 100).mean()
    assert lit(full, "a_vx") > 0.95 and lit(full, "a_wz") > 0.95
    assert 0.4 < lit(half, "a_vx") < 0.6, "a bar as long as its value"
    assert lit(half, "a_wz") < 0.05 and lit(half, "a_vy") > 0.95
    assert not np.array_equal(full[-16:], half[-16:]), "the active constraint is named"


@pytest.mark.once
def test_experiment_video(renderer, tmp_path):
    r = experiments.run("singularity", dtype=DTYPE, duration=1.0)
    path = video.save_experiment(r, tmp_path / "singularity.mp4", fps=10, size=(160, 120))
    av = pytest.importorskip("av", reason="MP4 needs PyAV (the video extra)")
    with av.open(str(path)) as f:
        images = [x.to_ndarray(format="rgb24") for x in f.decode(video=0)]
    assert len(images) == 10 and images[0].shape == (120, 160, 3)
    assert images[0][40:100].std() > 5, "the scene is rendered, not a blank frame"
    gif = video.save_experiment(r, tmp_path / "s.gif", fps=5, size=(160, 120))
    assert gif.stat().st_size > 1000
    with pytest.raises(ValueError, match=r"must end in \.mp4 or \.gif"):
        video.write([images[0]], tmp_path / "x.avi")


@pytest.mark.once
def test_cli_video(tmp_path, monkeypatch, capsys):
    from jaxcollab import cli

    get = experiments.presets.get
    monkeypatch.setattr(experiments.presets, "get", lambda n: get(n)._replace(duration=0.5))
    seen = []
    monkeypatch.setattr(video, "save_experiment", lambda r, p, **kw: seen.append(p) or p)
    argv = ["experiment", "angular", "--out", str(tmp_path), "--video"]
    assert cli.main(argv) == 0 and seen == [tmp_path / "angular.mp4"]

    def unavailable(r, p, **kw):
        raise video.RendererUnavailable("no display and no headless OpenGL")

    monkeypatch.setattr(video, "save_experiment", unavailable)
    assert cli.main(argv) == 3
    assert "no video: no display and no headless OpenGL" in capsys.readouterr().err


def test_no_renderer_is_said_clearly(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(video, "_BACKENDS", {"egl": "jaxcollab_no_such_backend"})
    with pytest.raises(video.RendererUnavailable, match="install libegl1 and libgl1-mesa-dri"):
        video.gl_backend()

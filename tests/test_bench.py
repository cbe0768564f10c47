"""The bench's photo-sized frames: a 640 x 480 frame at 1024 x 768 without depth, intrinsics scaled with it."""
import numpy as np

from tomatovision.bench import photo_sized
from tomatovision.synth.generator import make_frame


def test_photo_sized_frame():
    f = make_frame(1, 0, "d405", 1)[0]
    p = photo_sized(f)
    assert p.rgb.shape == (768, 1024, 3) and p.depth.shape == (768, 1024) and not p.depth.any()
    assert np.isclose(p.intrinsics.fx, f.intrinsics.fx * 1.6) and np.isclose(p.intrinsics.cx, 512.0)


def test_render_control_row_reports_trials_per_minute_and_where_the_time_goes(monkeypatch):
    """control.bench.run_render: the render-mode row of ``python -m tomatovision.bench --only control`` (here
    with the colour threshold as the model and 0.3 s trials, so that it is quick)."""
    from tomatovision.control import bench, episode_factory
    from tomatovision.control.harvest import HarvestServo

    real = episode_factory.make_episode

    def short(cfg, sc, seed):
        ep = real(cfg, sc, seed)
        return HarvestServo(ep.arm, ep.camera, ep.controller, T_max=0.3)

    monkeypatch.setattr(episode_factory, "make_episode", short)
    r = bench.run_render(n=2, model="cr-threshold")
    assert r["name"] == "control.render+cr-threshold" and r["trials"] == 2 and r["trials_per_min"] > 0
    assert r["frames_per_trial"] == 9 and r["model_runs_per_trial"] >= 3  # 0.3 s at 30 Hz, every 3rd frame
    assert 0 < r["px_per_frame"] < 640 * 480 and r["target_trials_per_min"] == 6.0
    for k in ("render_s_per_trial", "model_s_per_trial", "estimate_s_per_trial", "other_s_per_trial"):
        assert r[k] >= 0 or k == "other_s_per_trial"

"""The bench's photo-sized frames: a 640 x 480 frame at 1024 x 768 without depth, intrinsics scaled with it."""
import numpy as np

from tomatovision.bench import photo_sized
from tomatovision.synth.generator import make_frame


def test_photo_sized_frame():
    f = make_frame(1, 0, "d405", 1)[0]
    p = photo_sized(f)
    assert p.rgb.shape == (768, 1024, 3) and p.depth.shape == (768, 1024) and not p.depth.any()
    assert np.isclose(p.intrinsics.fx, f.intrinsics.fx * 1.6) and np.isclose(p.intrinsics.cx, 512.0)

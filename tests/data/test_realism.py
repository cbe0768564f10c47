"""Realism statistics: each one measures what it says on images built to have it, and a report compares with a
reference set."""
import cv2
import numpy as np
import pytest

from tomatovision.data.realism import RealismReport, image_stats, jpeg_blockiness, noise_sigma, spectrum_slope


def _pink(n=256, slope=-2.0, seed=0):
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(n)
    r = np.hypot(*np.meshgrid(f, f))
    r[0, 0] = 1
    spec = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) * r ** (slope / 2)
    img = np.real(np.fft.ifft2(spec))
    return ((img - img.min()) / np.ptp(img) * 200 + 20).astype(np.uint8)


def test_spectrum_slope_noise_and_blockiness_measure_what_they_say():
    assert spectrum_slope(_pink(slope=-2.0)) == pytest.approx(-2.0, abs=0.3)
    assert spectrum_slope(_pink(slope=-3.0)) == pytest.approx(-3.0, abs=0.3)
    flat = np.full((200, 200), 128, np.float32)
    noisy = np.clip(flat + np.random.default_rng(1).normal(0, 5, flat.shape), 0, 255).astype(np.uint8)
    assert noise_sigma(noisy) == pytest.approx(5.0, rel=0.1)
    img = cv2.GaussianBlur(_pink(512), (0, 0), 2)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 40])
    assert jpeg_blockiness(img) == pytest.approx(1.0, abs=0.03)
    assert jpeg_blockiness(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)) > 1.1


def test_report_gaps_against_a_reference():
    grey = _pink(256)
    rgb = np.dstack([grey, grey // 2, grey // 3])
    st = image_stats(rgb)
    assert 0 < st["saturation"] < 1 and st["clipped"] == 0 and st["L_mean"] > 0
    a = RealismReport("a", 1, {"L_mean": (50.0, 10.0), "jpeg_blockiness": (1.0, 0.01)})
    b = RealismReport("b", 1, {"L_mean": (40.0, 10.0), "jpeg_blockiness": (1.2, 0.01)}, reference=a)
    assert b.gaps()["L_mean"] == pytest.approx(1.0) and b.gaps()["jpeg_blockiness"] == pytest.approx(20.0)
    assert b.targets()["jpeg_blockiness"]["ok"] and not a.targets()["jpeg_blockiness"]["ok"]
    assert "gap 1.00 sd" in str(b) and b.to_dict()["reference"]["name"] == "a"

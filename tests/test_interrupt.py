"""Ctrl+C at any moment is "Aborted" with exit code 130, also when a library turns it into an ImportError
(open3d does, when interrupted while it loads); nothing half-written stays (issue 22)."""
from __future__ import annotations

import pytest
from click.testing import CliRunner

from tomatovision.cli import main


def _interrupted_import():
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt:
        raise ImportError("open3d: DLL load interrupted")


@pytest.mark.parametrize("raiser", [lambda: (_ for _ in ()).throw(KeyboardInterrupt()), _interrupted_import],
                         ids=["ctrl-c", "ctrl-c-inside-an-import"])
def test_ctrl_c_is_aborted_with_130(monkeypatch, tmp_path, raiser):
    import tomatovision.synth.generator as gen

    def boom(*a, **k):
        raiser()

    monkeypatch.setattr(gen, "generate", boom)
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["synth", "--out", str(out), "--frames", "1"])
    assert r.exit_code == 130, r.output
    assert "Aborted" in r.output and "Traceback" not in r.output
    assert not out.exists() and not list(tmp_path.glob(".out.partial-*"))


def test_a_plain_import_error_is_not_taken_for_ctrl_c(monkeypatch, tmp_path):
    import tomatovision.synth.generator as gen

    def boom(*a, **k):
        raise ImportError("no module named open3d")

    monkeypatch.setattr(gen, "generate", boom)
    r = CliRunner().invoke(main, ["synth", "--out", str(tmp_path / "o"), "--frames", "1"])
    assert r.exit_code != 130 and isinstance(r.exception, ImportError)

"""Progress bars: on when a person watches, off in logs and tests, forced either way by the caller."""

from __future__ import annotations

import io

import gprl
from gprl.progress import ProgressBar, show_progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_follows_the_terminal_unless_the_caller_decides(monkeypatch):
    monkeypatch.setattr("sys.stderr", io.StringIO())
    assert show_progress(None) is False and show_progress(True) is True
    monkeypatch.setattr("sys.stderr", _Terminal())
    assert show_progress(None) is True and show_progress(False) is False


def test_collect_and_evaluate_draw_a_bar_only_when_asked(capsys):
    gprl.collect_transitions("Pendulum-v1", 50, seed=0, progress=True)
    assert "Pendulum-v1" in capsys.readouterr().err
    gprl.collect_transitions("Pendulum-v1", 50, seed=0, progress=False)
    assert capsys.readouterr().err == ""


def test_a_disabled_bar_accepts_every_call():
    with ProgressBar(False, total=3, description="nothing", unit="step") as bar:
        bar.update(2)
        bar.set_postfix(best=1.0)
    assert bar.bar is None

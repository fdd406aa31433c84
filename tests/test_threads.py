"""Per-workload thread choices: rollouts single-threaded in torch, the kernel on every usable core."""

from __future__ import annotations

import pytest
import torch

from gprl.threads import kernel_threads, rollout_threads, usable_cores


def test_rollouts_run_single_threaded_and_restore_the_callers_setting():
    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with rollout_threads():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)


def test_the_kernel_uses_every_usable_core_unless_told(monkeypatch):
    monkeypatch.delenv("GPRL_KERNEL_THREADS", raising=False)
    assert kernel_threads() == usable_cores() >= 1
    monkeypatch.setenv("GPRL_KERNEL_THREADS", "1")
    assert kernel_threads() == 1


@pytest.mark.parametrize("value", ["0", "two", "-3"])
def test_a_bad_thread_count_in_the_environment_is_named(monkeypatch, value):
    monkeypatch.setenv("GPRL_ROLLOUT_THREADS", value)
    with pytest.raises(ValueError, match=f"GPRL_ROLLOUT_THREADS must be a positive integer, got '{value}'"):
        with rollout_threads():
            pass

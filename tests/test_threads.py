"""Per-workload thread choices: waiting threads sleep, and rollouts and kernel share or split the cores."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from gprl import threads


def test_import_gprl_makes_openmp_wait_passively_before_torch_loads():
    environment = {key: value for key, value in os.environ.items() if key not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    script = "import gprl, os, gprl.threads as t; print(os.environ.get('GOMP_SPINCOUNT'), t.passive_pool())"
    first = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment, check=True)
    assert first.stdout.split() == ["0", "True"]
    late = subprocess.run([sys.executable, "-c", "import torch; " + script], capture_output=True, text=True,
                          env=environment, check=True)
    assert late.stdout.split() == ["None", "False"]  # too late for OpenMP: the pools are kept apart


def test_rollouts_get_one_torch_thread_on_spinning_pools_and_restore_the_setting(monkeypatch):
    monkeypatch.setattr(threads, "_passive", False)
    monkeypatch.delenv("GPRL_ROLLOUT_THREADS", raising=False)
    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with threads.rollout_threads():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        monkeypatch.setattr(threads, "_passive", True)
        with threads.rollout_threads():
            assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)


def test_the_kernel_uses_every_usable_core_on_its_own_pool_unless_told(monkeypatch):
    monkeypatch.setattr(threads, "_passive", False)
    monkeypatch.delenv("GPRL_KERNEL_THREADS", raising=False)
    assert threads.kernel_threads() == threads.usable_cores() >= 1
    monkeypatch.setenv("GPRL_KERNEL_THREADS", "1")
    assert threads.kernel_threads() == 1


@pytest.mark.parametrize("value", ["0", "two", "-3"])
def test_a_bad_thread_count_in_the_environment_is_named(monkeypatch, value):
    monkeypatch.setenv("GPRL_ROLLOUT_THREADS", value)
    with pytest.raises(ValueError, match=f"GPRL_ROLLOUT_THREADS must be a positive integer, got '{value}'"):
        with threads.rollout_threads():
            pass

"""Torch's thread count: the cores other processes leave free, measured (dynshift.core.threads)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import torch

from dynshift.core.threads import Governor, Sample, free_cores, sample, threads_for


def test_free_cores_counts_other_processes_not_this_one() -> None:
    before = Sample(busy=1000, total=4000, own=0, at=0.0)  # 2 cores, jiffies summed over both
    # 1000 jiffies of 2000 busy: this process used 800 of them, the others 200
    after = Sample(busy=2000, total=6000, own=800, at=1.0)
    assert free_cores(before, after, cores=2) == pytest.approx(1.8)
    assert threads_for(1.8, 2) == 2 and threads_for(1.6, 2) == 1  # a core counts 3/4 free
    assert threads_for(1.1, 2) == 1 and threads_for(0.0, 2) == 1 and threads_for(7.9, 4) == 4


def test_a_busy_neighbour_takes_its_core_from_the_count() -> None:
    if sample() is None:
        pytest.skip("no /proc/stat here")
    cores = os.cpu_count() or 1
    neighbour = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)  # it is running
        before = sample()
        time.sleep(0.5)
        after = sample()
    finally:
        neighbour.kill()
        neighbour.wait()
    assert before is not None and after is not None
    assert free_cores(before, after, cores) <= cores - 0.5


def test_threads_and_omp_fix_the_count(monkeypatch: pytest.MonkeyPatch) -> None:
    old = torch.get_num_threads()
    try:
        governor = Governor()
        governor.request(3)
        governor.start()
        assert torch.get_num_threads() == 3 and governor.choice()["chosen_by"] == "--threads"
        governor.tick()  # fixed: never re-measured
        assert torch.get_num_threads() == 3
        monkeypatch.setenv("OMP_NUM_THREADS", "2")
        governor = Governor()
        assert governor.chooser() == "OMP_NUM_THREADS"  # what provenance says before a stage
        governor.start()
        assert torch.get_num_threads() == 2 and governor.source == "OMP_NUM_THREADS"
        monkeypatch.delenv("OMP_NUM_THREADS")
        governor = Governor()
        governor.start()
        if sample() is not None:
            assert governor.source == "measured"
            assert 1 <= torch.get_num_threads() <= (os.cpu_count() or 1)
    finally:
        torch.set_num_threads(old)

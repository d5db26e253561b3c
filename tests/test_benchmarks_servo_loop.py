"""benchmarks/servo_loop.py's pure parts: CPU per thread from /proc-style stat files, the ticks
that had a new frame, the tick statistics."""

import numpy as np
import pytest

from benchmarks.servo_loop import frame_stats, process_cpu_s, thread_cpu_s, tick_stats


def _stat(tid: int, comm: str, utime: int, stime: int) -> str:
    # pid (comm) state ppid pgrp session tty tpgid flags minflt cminflt majflt cmajflt utime stime
    return f"{tid} ({comm}) S 1 1 1 0 -1 0 0 0 0 0 {utime} {stime} 0 0 20 0 1 0\n"


def test_thread_cpu_sums_by_name_and_reads_odd_comm_names(tmp_path):
    tick = 100
    for tid, comm, u, s in [(11, "python", 300, 100), (12, "ov worker (1)", 50, 50),
                            (13, "python", 100, 0), (14, "python", 7, 3)]:
        (tmp_path / str(tid)).mkdir()
        (tmp_path / str(tid) / "stat").write_text(_stat(tid, comm, u, s))
    (tmp_path / "15").mkdir()                   # a thread that ended: no stat file
    out = thread_cpu_s(tmp_path, names={11: "MainThread", 14: "camera"})
    assert out["MainThread"] == pytest.approx(400 / tick)
    assert out["ov worker (1)"] == pytest.approx(100 / tick)   # parentheses inside comm
    assert out["python"] == pytest.approx(100 / tick)          # unnamed threads by comm
    assert out["camera"] == pytest.approx(10 / tick)
    assert thread_cpu_s(tmp_path / "missing") == {}


def test_process_cpu_of_a_gone_process_is_empty(tmp_path):
    (tmp_path / "stat").write_text(_stat(9, "python", 20, 30))
    assert process_cpu_s(tmp_path / "stat", "render-process") == {"render-process": 0.5}
    assert process_cpu_s(tmp_path / "nope", "render-process") == {}


def test_frame_stats_counts_fresh_ticks_without_the_end_row():
    tele = {"fresh": [1.0, 0.0, "True", 1.0, 0.0], "frame_age_s": [0.01, 0.043, 0.02, np.nan, 0.0]}
    fs = frame_stats(tele)
    assert fs["ticks"] == 4 and fs["fresh"] == 3
    assert fs["frame_age_ms"]["n"] == 3 and fs["frame_age_ms"]["max"] == pytest.approx(43.0)


def test_tick_stats_counts_overruns():
    t = np.array([0.0, 0.1, 0.2, 0.4, 0.5])          # one period of 0.2 s at 10 Hz
    st = tick_stats(t, np.array([0.05, 0.12, 0.05, 0.05]), 0.1)
    assert st["overruns"] == {"work_over_period": 1, "period_over_1.5x": 1}
    assert st["tick_period_ms"]["max"] == pytest.approx(200.0)

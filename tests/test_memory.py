"""The peak memory of a large run over its initial state (issue 15), measured in a fresh
process by the memory bench's child: the resident peak (VmHWM) reset once the start
exists, so only the run counts, with glibc's mmap threshold fixed so that the peak is what
the run holds live (see platoon.bench.memory)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import platoon
from platoon.bench.memory import measure
from platoon.simulate import _build, _MemorySink

#: 2 * 10^6 robots, 20 steps, two rows recorded (the start and the end: 96 bytes a robot).
N, STEPS = 2_000_000, 20
#: Bytes a robot the run may take over its start, live: the two rows (96), one copy of the
#: state (the sorted storage, 28, while the last row is written from it; the state and the
#: storage's order after), and a margin. It took 340-360 when the rows were copied in the
#: core, then concatenated, and 143 +- 1 while the state stood beside the sorted storage and
#: the last row was recorded from the state; the live peak is 125 at 1 and 2 threads.
#: Read from VmHWM: ru_maxrss carried pytest's own size into the child (228-295 in full runs).
MOST_BYTES_PER_ROBOT = 140


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the VmHWM reset is Linux's")
def test_a_large_run_peaks_under_its_bytes_per_robot() -> None:
    r = measure("core", N, STEPS)
    assert r.reset, "the peak could not be reset (/proc/self/clear_refs)"
    assert r.per_robot < MOST_BYTES_PER_ROBOT, (
        f"{r.per_robot:.1f} bytes a robot over the start "
        f"({(r.peak - r.baseline) / 1e6:.1f} MB for {N} robots)"
    )


def test_rows_recorded_in_place_equal_the_rows_returned() -> None:
    sc = platoon.load_scenario("reference-circle-2").with_(steps=7, record_every=2)
    sim = _build(sc, sc.integrator)
    ref = _build(sc, sc.integrator)
    sink = _MemorySink(sc)
    sink.advance(sim, 3, 2)
    sink.advance(sim, 4, 2)
    sink.snapshot(sim)
    parts = [ref.advance(3, 2), ref.advance(4, 2), ref.snapshot()]
    for name, a in sink.arrays.items():
        want = np.concatenate([p[name] for p in parts])
        assert a.shape == want.shape and a.tobytes() == want.tobytes(), name
    with pytest.raises(platoon.ConfigError, match=r"out\.x"):
        sim.advance_into(1, 1, {**sink.arrays, "x": sink.arrays["x"][:, :1]}, 0)
    with pytest.raises(platoon.ConfigError, match=r"out\.t"):
        sim.snapshot_into(sink.arrays, len(sink.arrays["t"]))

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
#: Bytes a robot the run may take over its start, live: the two rows (96) and a margin. The
#: first row's x and w are written from the start at the end, and the last row takes the
#: state over from the sorted storage (terms first, then x and w moved in as the storage
#: gives its room back, then the row put in robot order in place), so the most held at once
#: is the rows' terms and the storage beside the first row's terms, or the two rows: 97.5
#: here at 2 threads. It took 340-360 when the rows were copied in the core and then
#: concatenated, 143 +- 1 while the state stood beside the sorted storage, and 125 while the
#: last row was written beside the storage and the state taken back from it.
#: Read from VmHWM: ru_maxrss carried pytest's own size into the child (228-295 in full runs).
MOST_BYTES_PER_ROBOT = 110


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
    # The sink's last row took the simulation's state: the simulation refuses to go on.
    for call in (lambda: sim.advance_into(1, 1, sink.arrays, 0), sim.snapshot):
        with pytest.raises(platoon.ConfigError, match=r"simulation.*last snapshot"):
            call()
    with pytest.raises(platoon.ConfigError, match=r"out\.x"):
        ref.advance_into(1, 1, {**sink.arrays, "x": sink.arrays["x"][:, :1]}, 0)
    with pytest.raises(platoon.ConfigError, match=r"out\.t"):
        ref.snapshot_into(sink.arrays, len(sink.arrays["t"]))


@pytest.mark.parametrize(
    ("path", "start", "integrator", "threads"),
    [
        ("circle", "random", "euler", 1),
        ("circle", "random", "euler", 2),
        ("circle", "even", "euler", 2),
        ("lissajous", "crowded", "euler", 1),
        ("circle", "random", "rk4", 2),
    ],
)
def test_a_large_run_in_place_equals_the_rows_returned(path, start, integrator, threads) -> None:
    """A large platoon's run as ``simulate`` keeps it: the first row's x and w written from
    the start at the end, the last row taking the state over from the sorted storage (put
    in robot order in place), against the rows the core returns, bit for bit."""
    from platoon.bench.step import scenario

    sc = scenario(6000, path, 9, start).with_(record_every=3, integrator=integrator)
    sim = _build(sc, sc.integrator, threads)
    ref = _build(sc, sc.integrator, threads)
    sink = _MemorySink(sc)
    for a in sink.arrays.values():
        a.fill(np.nan)  # what the core leaves unwritten reads NaN
    for k in (1, 4, 4):
        sink.advance(sim, k, 3)
    sink.snapshot(sim)
    # The first row's x and w were left to the end, its terms written.
    assert sim.start_deferred
    assert np.isnan(sink.arrays["w"][0]).all() and np.isnan(sink.arrays["x"][0]).all()
    assert np.isfinite(sink.arrays["repulsion"][0]).all()
    traj = sink.trajectory(sc, sim, complete=True)
    parts = [ref.advance(1, 3), ref.advance(4, 3), ref.advance(4, 3), ref.snapshot()]
    for name, a in sink.arrays.items():
        want = np.concatenate([p[name] for p in parts])
        assert a.shape == want.shape and a.tobytes() == want.tobytes(), name
    x0, _ = sc.initial_state
    assert traj.x[0].tobytes() == np.asarray(x0, dtype=float).tobytes()

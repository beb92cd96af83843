"""The core's hardening (issue 10): robot mode at any size, no panic across the binding,
sizes checked before allocating, divergence stops a run, fork-safe thread pools."""

from __future__ import annotations

import importlib
import math
import multiprocessing
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import platoon
from platoon import ConfigError, SimulationError, _core

CONTROLLERS = [
    ("turn_then_go", "goal_barrier", "planned"),
    ("turn_then_go", "goal_barrier", "measured"),
    ("smooth", "goal_barrier", "planned"),
    ("smooth", "goal_barrier", "measured"),
    ("field", "continuous", "planned"),
]


def _robot_toml(n: int, controller: str, mode: str, feedback: str, *, steps: int = 3) -> str:
    # Spacing that fits n robots on the reference's circle (d_opt 90% of 2 pi / n), bodies of
    # 1 mm (5000 robots have 2.3 mm of path each); D scaled with d_opt keeps Euler's spacing
    # dynamics stable.
    d = 0.9 * 2 * math.pi / n
    return f"""
name = "robots-{n}"
steps = {steps}
dt = 0.1
[path]
type = "circle"
radius = 1.8
[control]
speed = -1.0
kw = 1.0
D = {d!r}
[spacing]
d_opt = {d!r}
r = {0.5 * d!r}
r_top = {0.2 * d!r}
[robots]
count = {n}
[robot]
controller = "{controller}"
body = {{ type = "box", size = [0.001, 0.001] }}
[orchestration]
mode = "{mode}"
feedback = "{feedback}"
[laser]
samples = 7
"""


@pytest.mark.parametrize("n", [33, 100, 1000, 4096, 5000])
@pytest.mark.parametrize(("controller", "mode", "feedback"), CONTROLLERS)
def test_robot_mode_runs_at_any_size(n, controller, mode, feedback):
    sc = platoon.Scenario.from_toml(_robot_toml(n, controller, mode, feedback))
    traj = platoon.simulate(sc, progress=False)
    assert traj.pose.shape == (4, n, 3)
    assert np.isfinite(traj.pose).all() and np.isfinite(traj.w).all()
    if mode == "goal_barrier":
        # The planner took its first step and handed its new positions out as goals; with
        # planned feedback they are exactly the numeric mode's first step.
        names = traj.events["names"]
        assert (names == "goal").sum() == n
        if feedback == "planned":
            numeric = platoon.simulate(sc.with_(robot_mode=None), steps=1, progress=False)
            np.testing.assert_array_equal(traj.goal[1], numeric.x[1])


def test_the_readme_bench_laser_case_runs():
    # `platoon bench --quick` died on its 50-robot laser case (the same panic).
    sc = platoon.Scenario.from_toml(_robot_toml(50, "turn_then_go", "goal_barrier", "planned"))
    traj = platoon.simulate(sc, threads=2, progress=False)
    assert traj.pose.shape == (4, 50, 3)


def test_a_panic_is_a_simulation_error_that_says_it_is_a_bug():
    for raise_it in (_core._panic_for_test, _core._panic_in_pool_for_test):
        with pytest.raises(SimulationError) as e:
            raise_it("invariant broken here")
        # An Exception (PanicException is a BaseException that `except Exception` misses).
        assert isinstance(e.value, Exception)
        assert "this is a bug" in str(e.value)
        assert "invariant broken here" in str(e.value)
    # The core still works afterwards.
    platoon.simulate(platoon.load_scenario("reference-circle-3"), steps=5)


def _laser_toml(samples: int) -> str:
    return f"""
name = "laser"
steps = 5
[path]
type = "circle"
radius = 1.8
[spacing]
d_opt_deg = 30
r_deg = 15
r_top_deg = 5
[robots]
count = 3
[robot]
controller = "turn_then_go"
[laser]
samples = {samples}
"""


@pytest.mark.parametrize("samples", [2**31, 2**40, 2**63 - 1])
def test_huge_laser_sample_counts_are_config_errors_not_aborts(tmp_path, samples):
    # In a subprocess: an allocation failure aborts the process it happens in.
    f = tmp_path / "laser.toml"
    f.write_text(_laser_toml(samples))
    run = subprocess.run(
        [sys.executable, "-m", "platoon.cli", "run", str(f), "--no-plots", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("platoon: error: laser.samples"), run.stderr
    assert "bytes" in last and "this machine has" in last, last


def test_recording_more_than_memory_is_a_config_error_naming_steps():
    sc = platoon.load_scenario("reference-circle-3")
    sim = importlib.import_module("platoon.simulate")._build(sc, "euler")
    with pytest.raises(ConfigError) as e:
        sim.advance(10**17, 1)
    assert e.value.field == "steps" and "bytes" in e.value.message


def test_a_run_that_explodes_but_stays_finite_is_a_simulation_error():
    sc = platoon.load_scenario("reference-circle-3")
    sc = sc.with_(control=platoon.Control(k=30.0, speed=1.0, kw=1.0, D=1.0))
    with (
        pytest.warns(platoon.PlatoonWarning, match="Euler is unstable"),
        pytest.raises(SimulationError, match="diverged"),
    ):
        platoon.simulate(sc)  # the published 999 steps: x reached 3e301 and exited 0


# --------------------------------------------------------------------------- fork safety


def _big_run(threads: int | None) -> np.ndarray:
    sc = platoon.Scenario(
        name="big",
        path=platoon.Circle(radius=1.8),
        spacing=platoon.Spacing(d_opt=1e-3, r=5e-4, r_top=2e-4),
        robots=platoon.Robots(count=5000, seed=3, layout="on_path", spread="random"),
        control=platoon.Control(D=1e-3),
        steps=20,
    )
    traj = platoon.simulate(sc, threads=threads, progress=False)
    return traj.x[-1]


def test_workers_forked_after_a_parallel_run_do_not_hang():
    expected = _big_run(2)
    np.testing.assert_array_equal(_big_run(None), expected)  # the shared pool, in the parent
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        futures = [pool.submit(_big_run, t) for t in (2, None, 2, 1)]
        results = [f.result(timeout=120) for f in futures]
    for r in results:
        np.testing.assert_array_equal(r, expected)


def test_a_bare_fork_after_a_parallel_run_runs_in_parallel_too():
    expected = _big_run(None)
    pid = os.fork()
    if pid == 0:  # the child: exit 0 only if its parallel run finished with the same bits
        ok = False
        try:
            ok = np.array_equal(_big_run(None), expected) and np.array_equal(_big_run(2), expected)
        finally:
            os._exit(0 if ok else 1)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            assert os.waitstatus_to_exitcode(status) == 0
            return
        time.sleep(0.05)
    os.kill(pid, 9)
    os.waitpid(pid, 0)
    pytest.fail("the forked child hung in its first parallel run")


def test_a_recording_larger_than_memory_is_refused_before_running():
    sc = platoon.load_scenario("reference-circle-3")
    with pytest.raises(ConfigError) as e:
        platoon.simulate(sc, steps=10**12)
    assert e.value.field == "steps"
    assert "bytes" in e.value.message and "stream_to" in e.value.message
    robots = platoon.load_scenario("reference-robots-3")
    with pytest.raises(ConfigError) as e:
        platoon.simulate(robots, steps=10**11)
    assert e.value.field == "steps" and "this machine has" in e.value.message


def test_internal_errors_name_the_scenario():
    # What a panic caught at the binding becomes (see the test above), as simulate passes it on.
    simulate_module = importlib.import_module("platoon.simulate")
    sc = platoon.load_scenario("reference-circle-3")
    with pytest.raises(SimulationError) as e, simulate_module._named_bugs(sc):
        _core._panic_for_test("broken")
    assert str(e.value).startswith("reference-circle-3: internal error (this is a bug")
    # Other simulation errors are left as they are.
    with pytest.raises(SimulationError) as e, simulate_module._named_bugs(sc):
        raise SimulationError("state became non-finite")
    assert str(e.value) == "state became non-finite"


def test_odometry_seeds_past_2_53_are_kept_whole():
    # The core read the seed as a float: 2^53 and 2^53 + 1 were the same seed.
    base = platoon.load_scenario("reference-robots-3").to_dict()

    def poses(seed: int) -> np.ndarray:
        data = {**base, "steps": 100}
        data["robot"] = {
            **data["robot"],
            "odometry": {"std_v": 0.05, "std_omega": 0.05, "seed": seed},
        }
        return platoon.simulate(platoon.Scenario.from_dict(data), progress=False).pose

    a, b = poses(2**53), poses(2**53 + 1)
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, poses(2**53))
    assert np.isfinite(poses(2**64 - 1)).all()


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"type": "box", "size": [0.15, -1.0]}, "robot.body.size[1]"),
        ({"type": "box", "size": [0.0, 0.15]}, "robot.body.size[0]"),
        ({"type": "disc", "radius": 0.0}, "robot.body.radius"),
    ],
)
def test_body_sizes_are_checked_once_by_the_core_naming_the_key(body, field):
    data = platoon.load_scenario("reference-robots-3").to_dict()
    data["robot"] = {**data["robot"], "body": body}
    with pytest.raises(ConfigError) as e:
        platoon.Scenario.from_dict(data)
    assert e.value.field == field and "must be > 0" in e.value.message


def test_an_address_space_limit_counts_as_the_memory_there_is():
    # Under `ulimit -v` (RLIMIT_AS) the checks use the limit, not the machine's memory: 10^8
    # robots are refused by name instead of aborting in an allocation (found by the fuzz suite).
    code = """
import resource
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, resource.RLIM_INFINITY))
import platoon
from platoon.config import memory
assert memory()[0] <= 3 << 30, memory()
try:
    platoon.Scenario.from_toml('''name = "many"
[path]
type = "circle"
radius = 1.8
[spacing]
d_opt = 1e-7
r = 5e-8
r_top = 1e-8
[robots]
count = 100000000
''')
except platoon.ConfigError as e:
    print(e.field, "|", e.message)
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    field, message = run.stdout.strip().split(" | ")
    assert field == "robots.count" and "this machine has 3.221 GB" in message, message

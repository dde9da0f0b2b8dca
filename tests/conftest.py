"""Shared test set-up: hypothesis profiles, the socketcan marker's skip rule, and the
fixtures that run an entry point as a subprocess and check its one-line errors, and that
compile C with the project's warning set.

Profiles: ``default`` (quick, for every run) and ``ci`` (many more examples,
selected with ``HYPOTHESIS_PROFILE=ci``, as ``.ci/run`` does).
"""

import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# The tlfm_rig fixture: its pytest11 entry point loads it where the package is installed
# with this checkout's metadata; this line where it is not (same name: loaded once).
pytest_plugins = ["rig.api.pytest_plugin"]

settings.register_profile("default", max_examples=200, deadline=None)
settings.register_profile(
    "ci", max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

# The properties whose examples are expensive draw fewer than the CI profile's 10,000:
# the number each draws, and (in the comment) what one example costs, measured under
# HYPOTHESIS_PROFILE=ci with --durations (the whole property at 10,000 examples, on a
# 2-core host shared with other work). Every other property draws the profile's count;
# the quick default profile (200) is below every number here, so it is unchanged.
# Top-level @given tests get theirs at collection; a test that builds its @given inside
# (tests/firmware_model/test_c_twin.py) asks the ci_examples fixture. Figures marked
# "at load 12" were measured with the host 6-7x oversubscribed (uptime's load 12-14),
# where the properties measured earlier ran 4-5x slower than their figures here; a
# property left at 10,000 for scale: test_crc8_h2f_matches_bitwise, 1.3 ms at load 14.
CI_EXAMPLES: dict[str, dict[str, int]] = {
    "tests/rig/analysis/test_control_metrics.py": {
        # a random trace of up to 128 rows, streamed and whole: 5.0 / 3.7 ms an example
        "test_streamed_equals_whole_trace_on_any_rows": 1_000,
        "test_blocks_leave_the_state_rows_leave_on_any_rows": 1_000,
    },
    "tests/rig/hil/test_fault_model.py": {
        # random traffic of up to hundreds of ticks through the lane: 18.6 ms an example
        "test_what_comes_out_at_a_tick_is_a_function_of_what_went_in_and_the_tick": 1_000,
        "test_the_rig_frames_pass_untouched_at_their_tick_and_draw_nothing": 1_000,
        "test_every_frame_is_delivered_lost_or_held": 1_000,
        # the babbler over random ticks: 3.4 ms an example
        "test_babble_at_a_tick_is_a_function_of_the_tick": 3_000,
    },
    "tests/firmware_model/test_supervisor.py": {
        # a sequence of random frames through the firmware: 3.3 ms an example
        "test_fuzz_frames_never_break_the_firmware": 2_000,
        # an outage and the ticks after it, in simulated time: 1.8 ms an example
        "test_seq_follows_the_plant_after_any_outage": 3_000,
    },
    "tests/rig/hil/test_fuzz_nodes.py": {
        # a sequence of random frames through both nodes: 2.6-3.2 ms an example
        "test_any_frames_self_clearing": 2_000,
        "test_good_ticks_run_the_controller_within_the_limit": 2_000,
        "test_any_frames_latching": 2_000,
        # a valid frame, one bit flipped, through its receiver: 1.2 ms an example
        "test_a_flipped_bit_is_a_crc_reject_at_its_receiver": 3_000,
    },
    "tests/firmware_model/test_c_twin.py": {
        # frame or input sequences through the C twin and the model: 4.7-4.9 ms an example
        "test_supervisor_and_node_on_random_frame_sequences": 2_000,
        "test_step_sequences": 2_000,
        # the C law against the Python one on random coefficients: 4.4 / 2.0 ms an example
        "test_law_on_any_coefficients_in_range": 3_000,
        "test_law_on_init_coefficients": 5_000,
        # the primitives, C against Python, on random operands: 7.6 ms an example at load 12
        "test_primitives": 3_000,
        # rig_link.c's reading of a random frame against the rig's: 4.8 ms at load 12
        "test_rig_link_reads_rig_control_as_the_rig_does": 3_000,
    },
    "tests/firmware_model/test_codec.py": {
        # a random message encoded, decoded and checked against cantools both ways:
        # 4.2-4.9 ms an example at load 12
        "test_sensor_round_trip_and_cantools": 3_000,
        "test_torque_round_trip_and_cantools": 3_000,
        "test_status_round_trip_and_cantools": 3_000,
        "test_control_round_trip_and_cantools": 3_000,
        "test_profile_round_trip_and_cantools": 3_000,
    },
    "tests/firmware_model/test_q15.py": {
        # up to 64 operands through CMSIS-DSP and the model: 13.8 / 4.6 ms an example at load 12
        "test_cmsis_binary_random": 3_000,
        "test_cmsis_clip": 2_000,
    },
    "tests/firmware_model/test_e2e_p2.py": {
        # a random payload's CRC against cantools', at each of the 16 counters (for each of
        # three messages) or at any length: 2.1-2.7 / 2.1 ms an example at load 12
        "test_every_counter_matches_cantools": 3_000,
        "test_profile2_crc_matches_cantools_any_length": 3_000,
    },
    "tests/firmware_model/test_smc_q15.py": {
        # one tick of the q15 law against the f64 one, with a boundary layer: 4.1 ms at load 12
        "test_one_tick_bound_boundary_layer": 3_000,
    },
    "tests/rig/hil/test_scenario.py": {
        # a random scenario document written and read back: 2.0 ms an example
        "test_the_toml_writer_round_trips": 2_000,
    },
    "tests/rig/hil/test_faults.py": {
        # a random --fault spec formatted and parsed: 1.7 ms an example
        "test_format_then_parse_is_the_identity": 2_000,
    },
    "tests/rig/offline/test_sil_batch.py": {
        # a random fault spec, seed and plant, the rig and the SIL batch for 0.4 s each:
        # 86 ms an example (the default profile draws 8; its ci_examples fixture)
        "test_any_faults_seed_and_plant_are_the_rig": 100,
    },
    "tests/rig/offline/test_c_fault_lane.py": {
        # a random spec and up to 3,000 ticks of both lanes and the babbler, C against
        # Python (UBSan build): 85 ms an example, 160 ms on a host at load 12 (the default
        # profile draws 25, through its ci_examples fixture)
        "test_the_c_lanes_and_babbler_deliver_and_inject_what_the_model_does": 250,
        # a random seed and a run of draws through both generators: 2.7 ms an example
        "test_the_c_generator_is_random_random_for_any_seed": 1_000,
    },
    "tests/rig/hil/test_plant_node.py": {
        # random torque frames into the plant: 1.4 ms an example
        "test_applied_torque_never_exceeds_the_limit": 3_000,
    },
}


def examples_for(nodeid: str) -> int:
    """The examples a property draws in the loaded profile (parametrized ids share one)."""
    path, _, name = nodeid.split("[", 1)[0].partition("::")
    wanted = CI_EXAMPLES.get(path, {}).get(name, settings().max_examples)
    return min(wanted, settings().max_examples)


def _fewer_examples(items: list[pytest.Item]) -> None:
    done: set[int] = set()
    for item in items:
        test = getattr(item, "obj", None)
        n = examples_for(item.nodeid)
        if test is None or id(test) in done or n == settings().max_examples:
            continue
        if "ci_examples" in getattr(item, "fixturenames", ()):
            continue  # its inner @given takes the count from the fixture
        done.add(id(test))
        if not hasattr(test, "hypothesis"):
            raise pytest.UsageError(f"CI_EXAMPLES names {item.nodeid}, which has no @given")
        settings(max_examples=n)(test)


@pytest.fixture
def ci_examples(request: pytest.FixtureRequest) -> int:
    """The examples this test's inner @given property draws (CI_EXAMPLES)."""
    return examples_for(request.node.nodeid)


def _have_vcan0() -> bool:
    return Path("/sys/class/net/vcan0").exists()


def pytest_configure(config: pytest.Config) -> None:
    # In CI's guest the SocketCAN suite must run, not skip: a missing vcan0 is an error there.
    if os.environ.get("TLFM_REQUIRE_SOCKETCAN") == "1" and not _have_vcan0():
        raise pytest.UsageError("TLFM_REQUIRE_SOCKETCAN=1 but there is no vcan0 on this kernel")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    _fewer_examples(items)
    if _have_vcan0():
        return
    skip = pytest.mark.skip(
        reason="no vcan0 here: run in the guest, tools/vcan-vm -- pytest -m socketcan"
    )
    for item in items:
        if "socketcan" in item.keywords:
            item.add_marker(skip)


REPO = Path(__file__).resolve().parents[1]
# python-can's own configuration: what can.util.load_config reads besides ~/.canrc,
# ~/.can and ~/can.conf (under HOME).
CAN_ENV = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


@pytest.fixture(autouse=True, scope="session")
def no_python_can_config(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A developer's python-can configuration (~/.canrc, CAN_INTERFACE, ...) must not
    change a test's bus: rig.run takes its interface from there when nothing else names
    one. HOME is an empty folder and the CAN_* variables are unset, for this process and
    the entry points it starts; the caches stay where they were (XDG_CACHE_HOME).
    /etc/can.conf cannot be moved aside; there is none on the project's machines."""
    saved = {k: os.environ.get(k) for k in ("HOME", "XDG_CACHE_HOME", *CAN_ENV)}
    os.environ.setdefault("XDG_CACHE_HOME", str(Path.home() / ".cache"))
    home = tmp_path_factory.mktemp("home")
    os.environ["HOME"] = str(home)
    for k in CAN_ENV:
        os.environ.pop(k, None)
    yield home
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


SimulateTrace = Callable[..., bytes]


@pytest.fixture(scope="session")
def simulate_trace(tmp_path_factory: pytest.TempPathFactory) -> SimulateTrace:
    """``simulate_trace("--controller", "q15", "--duration", "3")``: the trace file
    ``python -m rig.simulate ARGS --trace FILE --quiet`` writes, as bytes: the command's
    own ``main`` run in this process, the reference of the bit-identity tests. A process
    of its own would import numpy, python-can and the rig anew: under emulation (the
    guest's SocketCAN suite) that is most of two minutes a reference."""
    from rig.simulate import main as simulate_main

    def run(*args: str) -> bytes:
        out = tmp_path_factory.mktemp("simulate") / "simulate.csv"
        rc = simulate_main([*args, "--trace", str(out), "--quiet"])
        assert rc == 0, f"rig.simulate {' '.join(args)}: exit {rc}"
        return out.read_bytes()

    return run


RunModule = Callable[..., subprocess.CompletedProcess[str]]


@pytest.fixture(scope="session")
def run_module() -> RunModule:
    """``run_module("tools.busload", *args, cwd=REPO, timeout=120)``: ``python -m`` it.

    The child imports this checkout's packages (``PYTHONPATH`` starts with the repo
    root) from any ``cwd``, so a test that runs a tool elsewhere still tests this tree.
    """

    def run(
        module: str,
        *args: str,
        cwd: Path = REPO,
        timeout: float = 120,
        env: dict[str, str] | None = None,
    ) -> subprocess.CompletedProcess[str]:
        env = dict(os.environ if env is None else env)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
        cmd = [sys.executable, "-m", module, *args]
        return subprocess.run(
            cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
        )

    return run


@pytest.fixture(scope="session")
def one_line_error() -> Callable[..., str]:
    """``one_line_error(result, *words)``: exit 2, no stdout, no traceback, one stderr
    line holding every word; returns that line."""

    def check(result: subprocess.CompletedProcess[str], *words: str) -> str:
        assert result.returncode == 2, (result.stdout, result.stderr)
        assert result.stdout == "", result.stdout
        assert "Traceback" not in result.stderr, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        for word in words:
            assert word in lines[0], (word, lines[0])
        return lines[0]

    return check


@pytest.fixture(scope="session")
def gcc_strict() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``gcc_strict(*args)``: ``gcc`` with the project's C warning set (the port build's
    ``tools.port_report.WARN_FLAGS``, ``-Werror`` among them) and ``args``; asserts it
    succeeds. Skips the test where there is no gcc."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not found")
    from tools.port_report import WARN_FLAGS

    def compile_c(*args: str) -> subprocess.CompletedProcess[str]:
        r = subprocess.run(["gcc", *WARN_FLAGS, *args], capture_output=True, text=True, check=False)
        assert r.returncode == 0, r.stderr
        return r

    return compile_c


@pytest.fixture(scope="session")
def sil_node_exe() -> Path:
    """``firmware_model/c/sil_node`` (the C twin behind a SocketCAN socket), built once into
    the C twin's cache, as ``rig.api.sil_node`` runs it: the SocketCAN tests that start one
    share one build (under emulation a build takes most of a minute). Skips the test where
    there is no gcc or make."""
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc or make not found: sil_node cannot be built here")
    from rig.api.firmware import SIL_NODE
    from rig.native.twin import C_DIR, cached_library

    return cached_library(C_DIR, library=SIL_NODE)


@pytest.fixture
def udp_port() -> str:
    """A UDP port no one holds right now, for a test's udp_multicast bus
    (``--bus-kwargs port=N``): suites running side by side never share python-can's
    default port 43113. The port is free when picked; the test binds it moments later."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return str(s.getsockname()[1])


# A scenario that checks nothing: a short run without a scenario takes the paper's
# control checks (and a run of under 11 s fails its settling), so a test about something
# else runs this one.
UNCHECKED = str(REPO / "tests" / "unchecked.toml")
NO_CHECKS = ("--scenario", UNCHECKED)  # the options that run it

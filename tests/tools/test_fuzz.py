"""``python -m tools.fuzz``: counts, exit status, and that a crash or violation fails it."""

from pathlib import Path

import pytest

from tools import fuzz

N_FRAMES = 20_000


@pytest.fixture(scope="module")
def run(run_module):
    return lambda *args, **kw: run_module("tools.fuzz", *args, **kw)


def fields(stdout: str) -> dict[str, str]:
    """``label: value`` lines of the summary."""
    out = {}
    for line in stdout.splitlines()[1:]:
        label, sep, value = line.partition(":")
        if sep and not line.startswith(" "):
            out[label] = value.strip()
    return out


def counts(text: str) -> dict[str, int]:
    """``name 12, other name 3`` -> {name: 12, other name: 3}."""
    out = {}
    for part in text.split(", "):
        name, _, n = part.rpartition(" ")
        out[name] = int(n)
    return out


@pytest.fixture(scope="module")
def result(run):
    return run("--frames", str(N_FRAMES), "--seed", "3", cwd=Path("/"))  # runs from anywhere


def test_exit_zero_and_no_findings(result):
    assert result.returncode == 0, result.stdout + result.stderr
    f = fields(result.stdout)
    assert f["invariant violations"] == "0"
    assert f["crashes"] == "0"


def test_counts_add_up(result):
    f = fields(result.stdout)
    assert int(f["frames"]) == N_FRAMES
    mix = counts(f["frame mix"])
    assert sum(mix.values()) == N_FRAMES and all(mix.values())
    ticks = int(f["ticks"])
    assert N_FRAMES / 8 < ticks < N_FRAMES / 2
    states = counts(f["firmware ticks by state"])
    assert sum(states.values()) == ticks
    assert states["RUN"] > 0 and states["FAULT"] > 0  # the controller ran and the watchdog bit
    rejects = counts(f["firmware rejects"])
    assert set(rejects) == {"wrong_id", "wrong_length", "bad_crc", "stale_counter", "out_of_range"}
    assert all(rejects.values())
    plant = counts(f["plant rx"])
    assert sum(plant.values()) == N_FRAMES  # the plant sees every frame too
    sent, rejected = (int(w) for w in f["single-bit flips"].replace(",", "").split()[::2])
    assert sent == rejected == mix["bit-flipped"]
    assert float(f["frames/s"]) > 0 and float(f["seconds"]) > 0 and float(f["cpu seconds"]) > 0


def test_same_seed_same_counts(run, result):
    again = run("--frames", str(N_FRAMES), "--seed", "3")
    drop = ("seconds", "cpu seconds", "frames/s")
    a = {k: v for k, v in fields(result.stdout).items() if k not in drop}
    b = {k: v for k, v in fields(again.stdout).items() if k not in drop}
    assert a == b


@pytest.mark.parametrize("bad", [["--frames", "0"], ["--frames", "x"], ["--seed", "y"]])
def test_usage_errors_are_one_line_exit_2(run, one_line_error, bad):
    one_line_error(run(*bad), "error", bad[0])


def test_a_crash_is_counted_shown_and_fails_the_run(monkeypatch, capsys):
    real = fuzz.FirmwareNode.on_frame

    def fragile(self, can_id, is_ext, is_remote, is_error, data):
        if len(data) == 3:
            raise IndexError("boom")
        return real(self, can_id, is_ext, is_remote, is_error, data)

    monkeypatch.setattr(fuzz.FirmwareNode, "on_frame", fragile)
    assert fuzz.main(["--frames", "3000"]) == 1
    out = capsys.readouterr().out
    n = int(fields(out)["crashes"])
    assert n > 0
    assert "crash: firmware on_frame on (" in out and "IndexError: boom" in out
    assert out.count("  crash: ") == min(n, fuzz.MAX_SHOWN)


def test_a_torque_beyond_the_limit_is_a_violation(monkeypatch, capsys):
    real = fuzz.FirmwareNode.tick

    def too_strong(self):
        frames = real(self)
        self.last.u1 = 40_000  # beyond any int16 torque
        return frames

    monkeypatch.setattr(fuzz.FirmwareNode, "tick", too_strong)
    assert fuzz.main(["--frames", "200"]) == 1
    out = capsys.readouterr().out
    assert int(fields(out)["invariant violations"]) > 0
    assert "outside +-" in out

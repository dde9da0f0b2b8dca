"""``python -m tools.port_report``: the Cortex-M4 build fits the budgets; a missing toolchain
is exit 2."""

import json
import os
import shutil

import pytest

STEP_FLASH_BUDGET = 1024
SMC_RAM_BUDGET = 64


@pytest.fixture
def run(run_module):
    return lambda *args, **kw: run_module("tools.port_report", *args, timeout=600, **kw)


def test_missing_toolchain_says_how_to_install(run, tmp_path):
    env = dict(os.environ, PATH=str(tmp_path))  # nothing on PATH
    r = run(env=env)
    assert r.returncode == 2
    assert "arm-none-eabi-gcc" in r.stderr and "apt-get install gcc-arm-none-eabi" in r.stderr


def test_cortex_m4_build_within_budget(run, tmp_path):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")
    out = tmp_path / "report.json"
    r = run("--check", "--json", str(out), "--build", str(tmp_path / "build"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(out.read_text())
    assert rep["step"]["flash"] <= STEP_FLASH_BUDGET
    assert set(rep["step"]["functions"]) == {"smc_step_q15", "smc_law_q15"}
    assert rep["step"]["libcalls"] == []  # no libgcc helpers (64-bit shifts, soft float)
    assert rep["sizeof"]["smc_q15_t"] <= SMC_RAM_BUDGET
    assert rep["sizeof"]["smc_link_q15_t"] * 2 < rep["sizeof"]["smc_q15_t"]
    for group in ("controller", "supervisor", "node glue", "codec (generated)"):
        assert rep["groups"][group]["data"] == 0 and rep["groups"][group]["bss"] == 0
    # The step's stack is the step's and the law's frames; every frame is static.
    step = rep["stack"]["smc_step_q15"]
    assert step["path"] == ["smc_step_q15", "smc_law_q15"] and not step["not_static"]
    assert 0 < step["bytes"] < 512
    # Soft-float helpers appear only for cantools' unused range checks, and the linked image
    # (--gc-sections) drops them along with every other unused generated function.
    assert all(c.startswith("__aeabi_d") for c in rep["libcalls"])
    assert rep["image"]["from_libraries"] == []
    assert set(rep["codec_used"]) == {"tlfm_torque_cmd_pack", "tlfm_fw_status_pack"}
    assert "step flash:" in r.stdout and "sizeof(smc_q15_t) = " in r.stdout


def test_existing_json_is_refused_without_force(run, one_line_error, tmp_path):
    out = tmp_path / "report.json"
    out.write_text("precious")
    line = one_line_error(run("--json", str(out)))
    assert str(out) in line and "--force" in line and out.read_text() == "precious"

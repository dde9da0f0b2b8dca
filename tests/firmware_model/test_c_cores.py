"""The golden vectors on five emulated Arm cores: ``make -C firmware_model/c test-cmX``.

The runner and the firmware are built with the port's compiler and each core's flags
(arm-none-eabi-gcc -mcpu=cortex-mX -mthumb -O2) and run under QEMU on that core's board
with semihosting (newlib rdimon: files, argv, exit status), so the cross-compiled
instructions themselves, not a host build, are checked bit for bit. The cores with SSAT
(and QADD16/QSUB16) run the vectors twice: q15.h's instruction path, then its portable C
(-DQ15_PORTABLE). Skipped where make, arm-none-eabi-gcc or qemu-system-arm is missing.
"""

import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
PASS = re.compile(r"^total: (\d+) records in (\d+) files, 0 mismatches: PASS", re.M)
# core: (QEMU board, how many passes: 2 where the instruction and the portable path differ)
CORES = {
    "cm0": ("microbit", 1),
    "cm3": ("mps2-an385", 2),
    "cm4": ("mps2-an386", 2),
    "cm7": ("mps2-an500", 2),
    "cm33": ("mps2-an505", 2),
}


@pytest.mark.parametrize("core", sorted(CORES))
def test_vectors_bit_exact_on_core(make_c, tmp_path, core):
    for tool in ("make", "arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not found (apt-get install gcc-arm-none-eabi "
                        "libnewlib-arm-none-eabi qemu-system-arm)")  # fmt: skip
    board, passes = CORES[core]
    r = make_c(f"test-{core}", tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"qemu-system-arm {board})" in r.stdout, r.stdout
    runs = PASS.findall(r.stdout)
    assert len(runs) == passes, r.stdout
    n_files = len(list((C_DIR / "vectors").glob("*.txt")))
    for records, files in runs:
        assert int(files) == n_files
        assert int(records) > 25_000
    assert ("-DQ15_PORTABLE" in r.stdout) == (passes == 2), r.stdout

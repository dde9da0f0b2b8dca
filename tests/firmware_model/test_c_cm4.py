"""The golden vectors on an emulated Cortex-M4: ``make -C firmware_model/c test-cm4``.

The runner and the firmware are built with the port's compiler and flags
(arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -O2) and run under QEMU's
mps2-an386 board with semihosting (newlib rdimon: files, argv, exit status),
so the cross-compiled instructions themselves, not a host build, are checked
bit for bit. Skipped where arm-none-eabi-gcc or qemu-system-arm is missing.
"""

import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"


def test_vectors_bit_exact_on_cortex_m4(make_c, tmp_path):
    for tool in ("make", "arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not found (apt-get install gcc-arm-none-eabi "
                        "libnewlib-arm-none-eabi qemu-system-arm)")  # fmt: skip
    r = make_c("test-cm4", tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"^total: (\d+) records in (\d+) files, 0 mismatches: PASS", r.stdout, re.M)
    assert m is not None, r.stdout
    assert int(m.group(2)) == len(list((C_DIR / "vectors").glob("*.txt")))
    assert int(m.group(1)) > 25_000

"""pyxcp against the Cortex-M4 image under QEMU (mps2-an386) over python-can's slcan
(``socket://`` to the emulated UART), as against a board on a USB-CAN adapter: pyxcp's own
``xcp-info`` and ``xcp-id-scanner`` with the shipped configuration, a session's
SHORT_UPLOAD round trips and gain page; and the image's ELF: the XCP areas linked at the
map's addresses (pyelftools), so the A2L holds for the image as built.

The target idles (no START): its slave answers before a run, and a committed set waits for
the first tick. No assertion is on a wall-clock figure; the round trips are printed.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_model import xcp, xcp_map
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.hil.plant_node import PlantNode
from rig.hil.xcp_master import PlantXcp
from rig.plant.simulator import PlantSim
from tests.firmware_model.test_pil import image  # noqa: F401  (the module's fixture)
from tests.rig.hil.test_pyxcp import CONF, assert_clean, pyxcp_script
from tools import pil
from tools.port_report import INSN_PER_COUNT

pytestmark = pytest.mark.pil
elftools = pytest.importorskip("elftools", reason="the xcp extra: pip install -e '.[xcp]'")
pytest.importorskip("pyxcp", reason="the xcp extra: pip install -e '.[xcp]'")
from elftools.elf.elffile import ELFFile  # noqa: E402  (after the skip)

REPO = Path(__file__).resolve().parents[2]
SESSION = REPO / "tests" / "rig" / "hil" / "pyxcp_session.py"
TIMEOUT_S = 300  # against hangs only


def _slcan(port: int) -> list[str]:
    return ["--Can.interface=slcan", f"--Can.channel={pil.slcan_channel(port)}"]


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=REPO, env=pil.rig_env(), capture_output=True, text=True,
                          timeout=TIMEOUT_S, check=False)  # fmt: skip


def test_xcp_info_and_xcp_id_scanner_over_slcan(image: Path) -> None:  # noqa: F811
    with pil.qemu_target(image) as q:
        conf = ["-c", str(CONF), *_slcan(q.port)]
        info = assert_clean(_run([pyxcp_script("xcp-info"), *conf]))
        scan = assert_clean(_run([pyxcp_script("xcp-id-scanner"), *conf]))
    for line in (f"ASCII_TEXT: {xcp.ID_TEXT}", f"FILENAME: {xcp.ID_FILE}"):
        assert line in info and line in scan, (line, info, scan)
    assert "calpag: True" in info and "Done." in info


def test_short_upload_round_trip_and_the_gain_page_over_slcan(
    image: Path,  # noqa: F811
    tmp_path: Path,
) -> None:
    out = tmp_path / "session.json"
    with pil.qemu_target(image) as q:
        r = _run([sys.executable, str(SESSION), "-c", str(CONF), *_slcan(q.port),
                  "--ticks", "0", "--rtt", "200", "--k-sw", "0", "--out", str(out)])  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(out.read_text())
    s = smc_init_q15(SmcParams())  # the image's gains: smc_gains_paper.h
    for c in xcp_map.CAL_FIELDS:
        link = s.link1 if c.link == 1 else s.link2
        assert doc["gains_before"][c.name] == getattr(link, c.spec.field), c.name
    rtt = doc["rtt_us"]
    print(
        f"SHORT_UPLOAD over slcan to QEMU: median {rtt['median']:.0f} us, "
        f"p99 {rtt['p99']:.0f} us, min {rtt['min']:.0f} us ({rtt['n']} round trips)"
    )


AREAS = (  # the image's objects at the map's addresses (target/main.c, target/an386.ld)
    (".xcp_cal", "xcp_cal_work", xcp_map.CAL_BASE, xcp_map.CAL_SIZE),
    (".xcp_meas", "xcp_meas_page", xcp_map.MEAS_BASE, xcp_map.MEAS_SIZE),
)


def test_the_image_links_the_xcp_pages_at_the_maps_addresses(image: Path) -> None:  # noqa: F811
    with image.open("rb") as f:
        elf = ELFFile(f)
        symtab = elf.get_section_by_name(".symtab")
        symbols = {sym.name: sym for sym in symtab.iter_symbols()}
        for section, name, address, size in AREAS:
            sec = elf.get_section_by_name(section)
            assert sec is not None, f"{section}: no such section in the image"
            assert (sec["sh_addr"], sec["sh_size"]) == (address, size), section
            sym = symbols.get(name)
            assert sym is not None, f"{name}: no such symbol"
            assert (sym["st_value"], sym["st_size"]) == (address, size), name
        # The ID area (GET_ID's strings, the A2L's name and CRC) is the Python slave's, byte
        # for byte, somewhere in the image's flash.
        flash = b"".join(s.data() for s in elf.iter_sections() if s["sh_type"] == "SHT_PROGBITS"
                         and s["sh_flags"] & 0x2 and s["sh_addr"] < xcp_map.CAL_BASE)  # fmt: skip
        assert xcp.ID_AREA in flash


PROFILE_MEASURE = pil.DAQ_PROFILE  # link 1's values in 4 DTOs a tick
PROFILE_TICKS = 1050  # the reports after ticks 100..1000 arrive before the plant's last tick


def _step_profile(image: Path, xcp: PlantXcp | None) -> dict[str, float]:  # noqa: F811
    log = pil.FrameLog()
    with pil.qemu_target(image, icount=True) as q:
        rec, missing = pil.run_lockstep(q.port, PlantNode(PlantSim()), PROFILE_TICKS, log, xcp)
    assert missing == 0 and len(rec.x) == PROFILE_TICKS
    return pil.profile_summary(log.frames)["step"]


def test_the_per_tick_xcp_work_in_instructions_under_icount(image: Path) -> None:  # noqa: F811
    """fw_node_tick's FwProfile windows (SysTick counts, 40 instructions each under -icount
    shift=0) without a master and with the rig's master connected and a DAQ list running:
    the difference is the XCP work of a tick (the set taken, the measurement page, the DTOs)."""
    plain = _step_profile(image, None)
    xcp_run = PlantXcp((), PROFILE_MEASURE)
    daq = _step_profile(image, xcp_run)
    assert xcp_run.layout is not None
    dtos = xcp_run.layout.dtos_per_tick
    per_tick = {k: (daq[k] - plain[k]) * INSN_PER_COUNT for k in ("mean", "max")}
    assert per_tick["mean"] > 0, (plain, daq)  # the page and the DTOs cost something
    n = INSN_PER_COUNT
    print(
        f"fw_node_tick, instructions (mean / max): {plain['mean'] * n:.0f} / "
        f"{plain['max'] * n:.0f} alone, {daq['mean'] * n:.0f} / {daq['max'] * n:.0f} with "
        f"a DAQ list of {len(PROFILE_MEASURE)} measurements in {dtos} DTOs a tick: XCP "
        f"{per_tick['mean']:.0f} mean, {per_tick['max']:.0f} max"
    )

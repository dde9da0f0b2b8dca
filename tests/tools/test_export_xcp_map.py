"""``python -m tools.export_xcp_map``: the committed C map is a fresh generation of
firmware_model.xcp_map, and the map itself holds together."""

import itertools
import re
from dataclasses import fields
from pathlib import Path

import pytest

from firmware_model import xcp, xcp_map
from firmware_model.smc_q15 import SmcLinkQ15

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "firmware_model" / "c" / "xcp_map.h"
COMMITTED_FILL = REPO / "firmware_model" / "c" / "generated" / "xcp_meas_fill.h"


REGENERATE = (
    "python -m tools.export_xcp_map --out firmware_model/c/xcp_map.h "
    "--meas-fill firmware_model/c/generated/xcp_meas_fill.h --force"
)


def test_committed_map_header_and_meas_fill_are_a_fresh_generation(run_module, tmp_path):
    out, fill = tmp_path / "xcp_map.h", tmp_path / "xcp_meas_fill.h"
    r = run_module("tools.export_xcp_map", "--out", str(out), "--meas-fill", str(fill))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == COMMITTED.read_bytes(), f"c/xcp_map.h is stale: {REGENERATE}"
    assert fill.read_bytes() == COMMITTED_FILL.read_bytes(), (
        f"c/generated/xcp_meas_fill.h is stale: {REGENERATE}"
    )


@pytest.mark.parametrize("existing", ["--out", "--meas-fill"])
def test_an_existing_output_needs_force_and_nothing_is_written(run_module, tmp_path, existing):
    paths = {"--out": tmp_path / "xcp_map.h", "--meas-fill": tmp_path / "xcp_meas_fill.h"}
    paths[existing].write_text("old")
    r = run_module("tools.export_xcp_map", *(str(a) for kv in paths.items() for a in kv))
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr
    assert paths[existing].read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == [paths[existing].name]


def test_meas_fill_puts_every_measurement_from_its_source_in_page_order():
    puts = re.findall(
        r"xcp_meas_put\(x, XCP_MEAS_(\w+), (.*), (\d)u\);", COMMITTED_FILL.read_text()
    )
    assert [name.lower() for name, _, _ in puts] == [m.name for m in xcp_map.MEASUREMENTS]
    for (_, value, size), m in zip(puts, xcp_map.MEASUREMENTS, strict=True):
        root, path = m.source.split(".", 1)
        assert value.endswith({"fw": "fw->", "out": "out->", "xcp": "x->"}[root] + path)
        assert int(size) == xcp_map.CTYPES[m.ctype].size, m.name


def test_calibration_fields_are_smc_link_q15_t_in_order_without_overlap():
    assert [f.field for f in xcp_map.LINK_FIELDS] == [f.name for f in fields(SmcLinkQ15)]
    end = 0
    for f in xcp_map.LINK_FIELDS:
        size = xcp_map.CTYPES[f.ctype].size
        assert f.offset >= end and f.offset % size == 0, f.field  # the C layout
        end = f.offset + size
    assert end <= xcp_map.LINK_SIZE
    assert len(xcp_map.CAL_FIELDS) == 22
    assert xcp_map.CAL_COMMIT == xcp_map.CAL_BASE + xcp_map.CAL_SIZE - 1


def test_areas_do_not_overlap_and_measurements_fit_their_page():
    areas = sorted(
        (
            (xcp_map.CAL_BASE, xcp_map.CAL_SIZE),
            (xcp_map.MEAS_BASE, xcp_map.MEAS_SIZE),
            (xcp_map.ID_BASE, xcp_map.ID_SIZE),
        )
    )
    for (a, n), (b, _) in itertools.pairwise(areas):
        assert a + n <= b
    names = [m.name for m in xcp_map.MEASUREMENTS]
    assert len(set(names)) == len(names)
    for m in xcp_map.MEASUREMENTS:
        size = xcp_map.CTYPES[m.ctype].size
        assert xcp_map.MEAS_BASE <= m.address <= xcp_map.MEAS_BASE + xcp_map.MEAS_SIZE - size
    assert len(xcp.ID_AREA) == xcp_map.ID_SIZE


def test_declared_ranges_fit_their_c_types():
    for f in xcp_map.LINK_FIELDS:
        c = xcp_map.CTYPES[f.ctype]
        lo = -(1 << (8 * c.size - 1)) if c.signed else 0
        hi = (1 << (8 * c.size - 1)) - 1 if c.signed else (1 << (8 * c.size)) - 1
        assert lo <= f.raw_min <= f.raw_max <= hi, f.field

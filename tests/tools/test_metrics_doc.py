"""docs/api/metrics.rst is written from rig.hil.metrics' records: the committed page is
the one `tools.metrics_doc` writes, and every record's key is on it."""

import dataclasses
from pathlib import Path

from rig.hil import metrics
from tools import metrics_doc


def test_the_committed_metrics_page_is_fresh() -> None:
    assert metrics_doc.main(["--check"]) == 0, "run python -m tools.metrics_doc"


def test_a_stale_page_is_caught(tmp_path: Path) -> None:
    page = tmp_path / "metrics.rst"
    page.write_text(metrics_doc.render().replace("``firmware_ran``", "``firmware_went``"))
    assert metrics_doc.main(["--check", "--out", str(page)]) == 1
    assert metrics_doc.main(["--out", str(page)]) == 0
    assert metrics_doc.main(["--check", "--out", str(page)]) == 0


def test_every_key_of_every_record_is_on_the_page() -> None:
    text = metrics_doc.render()
    for cls in metrics.RECORDS:
        for f in dataclasses.fields(cls):
            assert f"   * - ``{f.name}``" in text, f"{cls.__name__}.{f.name}"
            assert f.metadata["doc"], f"{cls.__name__}.{f.name} has no doc"

"""The settings page is generated from the settings' metadata, and the committed one
is that output (regenerate it with ``python -m tools.settings_doc``)."""

from pathlib import Path

from rig.hil import settings
from rig.hil.config import RunConfig
from tools import settings_doc


def test_the_committed_page_is_fresh() -> None:
    committed = settings_doc.OUT.read_text(encoding="utf-8")
    assert committed == settings_doc.render(), "run: python -m tools.settings_doc"


def test_the_page_lists_every_setting_with_its_option(tmp_path: Path) -> None:
    out = tmp_path / "settings.rst"
    assert settings_doc.main(["--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    for name, (_, f) in settings.names(RunConfig).items():
        assert f"   * - ``{name}``\n" in text, name
        for option in settings.meta(f).option:
            assert f"``{option}``" in text, option
    assert "``controller.zeta``\n     - ``--zeta``\n     - float\n     - ``0.1``" in text

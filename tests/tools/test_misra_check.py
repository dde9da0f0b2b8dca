"""``tools/misra_check.py`` and the deviation register: both ways, exact counts, and cppcheck
reads the register as its --suppressions-list. The cppcheck runs skip without cppcheck."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tools import misra_check
from tools.misra_check import Entry, Finding, RegisterError, check, parse_register

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
REGISTER = C_DIR / "misra" / "deviations.txt"


def _make_var(name: str) -> list[str]:
    """A variable of the Makefile, as make expands it."""
    r = subprocess.run(
        ["make", "-s", "-C", str(C_DIR), "--eval", f"print-var: ; @echo $({name})", "print-var"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return r.stdout.split()


@pytest.fixture(scope="module")
def cppcheck_cmd() -> list[str]:
    if shutil.which("cppcheck") is None or shutil.which("make") is None:
        pytest.skip("cppcheck not found (apt-get install cppcheck)")
    return ["cppcheck", *_make_var("MISRA_FLAGS"), *_make_var("MISRA_SRC")]


@pytest.fixture(scope="module")
def findings(cppcheck_cmd: list[str]) -> list[Finding]:
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(C_DIR)
        return misra_check.parse_findings(misra_check.run_cppcheck(cppcheck_cmd))


def test_register_covers_every_finding_with_exact_counts(findings: list[Finding]) -> None:
    entries = parse_register(REGISTER.read_text(encoding="utf-8"))
    assert findings  # the addon ran and found its (deviated) findings
    assert check(findings, entries) == []


def test_a_finding_outside_the_register_fails(findings: list[Finding]) -> None:
    entries = parse_register(REGISTER.read_text(encoding="utf-8"))
    new = Finding("fw.c", 1, "misra-c2012-13.5")
    problems = check([*findings, new], entries)
    assert problems == ["fw.c:1: misra-c2012-13.5: not in the register (fix it or deviate)"]


def test_one_more_finding_of_a_deviated_rule_fails(findings: list[Finding]) -> None:
    entries = parse_register(REGISTER.read_text(encoding="utf-8"))
    problems = check([*findings, Finding("fw.c", 1, "misra-c2012-15.5")], entries)
    assert len(problems) == 1 and "misra-c2012-15.5:fw.c states" in problems[0]


def test_an_entry_that_matches_nothing_fails(findings: list[Finding]) -> None:
    text = REGISTER.read_text(encoding="utf-8")
    text += "\n# 15.5 (advisory), nowhere.c: stale.\nmisra-c2012-15.5:nowhere.c  # 1\n"
    problems = check(findings, parse_register(text))
    assert len(problems) == 1 and "nowhere.c states 1 findings, covers 0" in problems[0]


def test_cppcheck_reads_the_register_as_its_suppressions_list(cppcheck_cmd: list[str]) -> None:
    r = subprocess.run(
        [*cppcheck_cmd, f"--suppressions-list={REGISTER}", "--error-exitcode=1"],
        cwd=C_DIR, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_register_holds_no_rule_text() -> None:
    """Rules by number only: the rule-numbers file names no rule but a placeholder."""
    placeholder = (C_DIR / "misra" / "rule-numbers.txt").read_text(encoding="utf-8")
    assert placeholder.count("Rule ") == 1 and "Rule 99.99" in placeholder


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("misra-c2012-15.5:fw.c  # 2\n", "no comment saying why"),
        ("# why\nmisra-c2012-15.5:fw.c\n", "is not 'ID[:FILE[:LINE]]  # COUNT'"),
        ("# why\n#\nmisra-c2012-15.5:fw.c  # 2\n", "a bare '#'"),
        ("# why\nmisra-c2012-15.5:fw.c  # 2\nmisra-c2012-15.5:q15.h  # 1\n", "no comment"),
    ],
)
def test_malformed_register_is_refused(text: str, words: str) -> None:
    with pytest.raises(RegisterError, match=re.escape(words)):
        parse_register(text)


def test_entry_scopes_file_and_line() -> None:
    [e] = parse_register("# why\nmisra-c2012-12.1:target/*.c:41  # 1\n")
    assert e == Entry("misra-c2012-12.1", "target/*.c", 41, 1, 2)
    assert e.covers(Finding("target/profile.c", 41, "misra-c2012-12.1"))
    assert not e.covers(Finding("target/profile.c", 42, "misra-c2012-12.1"))
    assert not e.covers(Finding("fw.c", 41, "misra-c2012-12.1"))


def test_cli_missing_cppcheck_and_bad_register_are_exit_2(tmp_path: Path) -> None:
    script = str(REPO / "tools" / "misra_check.py")
    r = subprocess.run([sys.executable, script, str(REGISTER), "--", "no-such-cppcheck"],
                       capture_output=True, text=True, check=False)  # fmt: skip
    assert r.returncode == 2 and "no-such-cppcheck not found" in r.stderr
    bad = tmp_path / "deviations.txt"
    bad.write_text("misra-c2012-15.5:fw.c  # 2\n")
    r = subprocess.run([sys.executable, script, str(bad), "--", sys.executable, "-c", "pass"],
                       capture_output=True, text=True, check=False)  # fmt: skip
    assert r.returncode == 2 and "no comment saying why" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1

"""Run cppcheck's MISRA C:2012 addon and hold its findings to the deviation register.

Usage (``make -C firmware_model/c misra`` runs it)::

    python3 tools/misra_check.py REGISTER -- cppcheck [OPTIONS] FILE...

Runs the cppcheck command as given (adding ``--template`` to read its findings) with no
suppressions, then checks both ways against ``REGISTER``, a cppcheck suppressions file
(``--suppressions-list`` reads it as is) in which every entry

* is ``misra-c2012-R.N:FILE`` (or ``ID:FILE:LINE``, or a cppcheck check id such as
  ``comparePointers``), preceded by a comment saying the rule, the place, the reason and
  why the deviation is safe, and
* ends in ``# N``: the number of findings it covers, exactly.

It fails (exit 1) on a finding no entry covers, and on an entry that covers a different
number of findings than it states (0 included: an entry that matches nothing). A new
finding of an already-deviated rule in the same file therefore fails too, until its
count is raised, with its reason, in the register. A missing cppcheck or a malformed
register is exit 2. The rule texts are not used (nor needed): findings are by number.

Stdlib only, so that make can run it without the project's environment; the exit codes
are rig.cli's (EXIT_FAILED_EXPECTATION, EXIT_USAGE).
"""

import re
import shutil
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path

EXIT_FAILED = 1
EXIT_USAGE = 2
PROG = "tools/misra_check.py"
TEMPLATE = "{file}:{line}: {id}: {message}"
FINDING = re.compile(r"^(?P<file>[^:\s][^:]*):(?P<line>\d+): (?P<id>[\w.-]+): ")
ENTRY = re.compile(
    r"^(?P<id>[\w.-]+)(?::(?P<file>[^:\s]+))?(?::(?P<line>\d+))?\s+#\s*(?P<count>\d+)\s*$"
)


class RegisterError(Exception):
    """The register cannot be read as this script and cppcheck both read it."""


@dataclass(frozen=True)
class Finding:
    file: str
    line: int
    id: str


@dataclass(frozen=True)
class Entry:
    id: str
    file: str | None
    line: int | None
    count: int
    where: int  # line number in the register

    def covers(self, f: Finding) -> bool:
        return (
            f.id == self.id
            and (self.file is None or fnmatchcase(f.file, self.file))
            and (self.line is None or f.line == self.line)
        )

    def label(self) -> str:
        return ":".join(str(p) for p in (self.id, self.file, self.line) if p is not None)


def parse_register(text: str) -> list[Entry]:
    """The entries of a register; each needs a count and a comment block above it."""
    entries: list[Entry] = []
    commented = False
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            commented = False
        elif line in ("#", "/"):
            raise RegisterError(f"line {n}: a bare {line!r}: cppcheck reads it as an entry")
        elif line.startswith(("#", "//")):
            commented = True
        else:
            m = ENTRY.match(line)
            if m is None:
                raise RegisterError(f"line {n}: {line!r} is not 'ID[:FILE[:LINE]]  # COUNT'")
            if not commented:
                raise RegisterError(f"line {n}: {m['id']} has no comment saying why")
            lineno = int(m["line"]) if m["line"] else None
            entries.append(Entry(m["id"], m["file"], lineno, int(m["count"]), n))
            commented = False  # the next entry needs its own
    return entries


def parse_findings(output: str) -> list[Finding]:
    found = []
    for line in output.splitlines():
        m = FINDING.match(line)
        if m is not None:
            found.append(Finding(m["file"], int(m["line"]), m["id"]))
    return found


def check(findings: list[Finding], entries: list[Entry]) -> list[str]:
    """One line per problem: a finding no entry covers, an entry whose count is wrong."""
    covered: Counter[int] = Counter()
    problems = []
    for f in findings:
        entry = next((e for e in entries if e.covers(f)), None)
        if entry is None:
            problems.append(f"{f.file}:{f.line}: {f.id}: not in the register (fix it or deviate)")
        else:
            covered[entry.where] += 1
    for e in entries:
        if covered[e.where] != e.count:
            problems.append(
                f"register line {e.where}: {e.label()} states {e.count} findings, "
                f"covers {covered[e.where]}: update the entry (and its reason) or remove it"
            )
    return problems


def by_rule(findings: list[Finding]) -> str:
    counts = Counter(f.id.removeprefix("misra-c2012-") for f in findings)
    key = [(tuple(int(p) if p.isdigit() else 0 for p in r.split(".")), r) for r in counts]
    return ", ".join(f"{r} x{counts[r]}" for _, r in sorted(key))


def run_cppcheck(cmd: list[str]) -> str:
    r = subprocess.run([*cmd, f"--template={TEMPLATE}"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RegisterError(f"{' '.join(cmd[:1])} failed (exit {r.returncode}):\n{r.stderr}")
    return r.stderr


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[1] != "--":
        print(f"usage: {PROG} REGISTER -- cppcheck [OPTIONS] FILE...", file=sys.stderr)
        return EXIT_USAGE
    register, cmd = Path(argv[0]), argv[2:]
    if shutil.which(cmd[0]) is None:
        print(f"{PROG}: error: {cmd[0]} not found (apt-get install cppcheck)", file=sys.stderr)
        return EXIT_USAGE
    try:
        entries = parse_register(register.read_text(encoding="utf-8"))
        findings = parse_findings(run_cppcheck(cmd))
    except (OSError, RegisterError) as e:
        print(f"{PROG}: error: {register}: {e}", file=sys.stderr)
        return EXIT_USAGE
    problems = check(findings, entries)
    for p in problems:
        print(p)
    verdict = "FAIL" if problems else "PASS"
    print(
        f"misra: {len(findings)} findings, {len(entries)} register entries, "
        f"{len(problems)} problems: {verdict}\n  by rule: {by_rule(findings) or 'none'}"
    )
    return EXIT_FAILED if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

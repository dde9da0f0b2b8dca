"""A campaign's results on disk: ``DIR/results/`` (Parquet only) and ``DIR/manifest.json``.

One Parquet file per chunk of instances, written by the client from the rows
the workers return (a cluster needs no shared file system), atomically (a
temporary file, then ``os.replace``), so a killed run leaves only whole
chunks and ``--resume`` runs the missing ones. The rows hold only what is
deterministic (inputs, metrics, verdict): timing, hosts and workers go to the
manifest, so two runs' tables compare equal.
"""

__all__ = ["ResultStore", "ResultsError", "chunk_plan", "table_schema"]

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from rig.campaign.engine import chunk_bounds
from rig.campaign.spec import Spec
from rig.campaign.verdict_columns import METRICS

_ARROW = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
MANIFEST = "manifest.json"


class ResultsError(Exception):
    """An output directory that cannot take this campaign: the message says what to do."""


def table_schema(spec: Spec) -> pa.Schema:
    """instance, part, every varied input, every metric, the verdict: the same for every
    chunk of a campaign (a metric a path does not measure is null)."""
    cols = [("instance", pa.int64()), ("part", pa.string())]
    cols += [(k, _ARROW[type(spec.base[k])]) for k in spec.varied]
    cols += [(k, _ARROW[t]) for k, t in METRICS.items()]
    cols += [("verdict", pa.string()), ("failed", pa.string()), ("error", pa.string())]
    return pa.schema(cols)


def chunk_plan(spec: Spec, chunk: int) -> list[tuple[int, int]]:
    """The campaign's tasks as instance ranges: ``chunk`` at a time on the batch path and
    the SIL batch, one at a time on the lock-step rig."""
    plan: list[tuple[int, int]] = []
    for p in spec.parts:
        size = 1 if p.path == "lockstep" and spec.lockstep == "rig" else chunk
        plan += [(p.offset + a, p.offset + b) for a, b in chunk_bounds(p.size, size)]
    return plan


def _write_atomic(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


class ResultStore:
    """``DIR/results/chunk-NNNNNN.parquet`` and ``DIR/manifest.json`` of one campaign."""

    def __init__(self, out: Path, spec: Spec, chunk: int) -> None:
        self.out = out
        self.results = out / "results"
        self.spec = spec
        self.chunk = chunk
        self.schema = table_schema(spec)
        self.plan = chunk_plan(spec, chunk)

    def chunk_file(self, k: int) -> Path:
        return self.results / f"chunk-{k:06d}.parquet"

    def check(self, resume: bool, force: bool) -> None:
        """Refuse (creating nothing) a directory that holds another campaign's results, or
        any results without --resume or --force."""
        m = self.out / MANIFEST
        if not m.exists() and not self.results.exists():
            if self.out.exists() and not self.out.is_dir():
                raise ResultsError(f"--out {self.out}: not a directory; give a directory")
            return
        if force:
            return
        if not resume:
            raise ResultsError(
                f"--out {self.out}: holds a campaign's results; add --resume to finish it "
                "or --force to start again"
            )
        old = self.read_manifest()
        self._check_lockstep(old)
        if old.get("spec_digest") != self.spec.digest or old.get("chunk") != self.chunk:
            raise ResultsError(
                f"--out {self.out}: holds the results of another spec or chunk size "
                f"({old.get('spec_name')!r}, chunk {old.get('chunk')}); resume with the same "
                "spec and --chunk, or use another --out"
            )

    def _check_lockstep(self, old: dict[str, Any]) -> None:
        """The lock-step backend chunks the plan (the rows are the same): a resume takes the
        backend the results were made with."""
        if not any(p.path == "lockstep" for p in self.spec.parts):
            return
        was = old.get("lockstep", "rig")  # a manifest before the SIL batch: the rig's
        if was != self.spec.lockstep:
            raise ResultsError(
                f"--out {self.out}: its lock-step parts ran on {was!r} in tasks of another "
                f"size; resume with --lockstep {was}, or use another --out"
            )

    def read_manifest(self) -> dict[str, Any]:
        try:
            d = json.loads((self.out / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ResultsError(f"--out {self.out}: unreadable {MANIFEST} ({e})") from None
        return d if isinstance(d, dict) else {}

    def begin(self, force: bool) -> None:
        self.results.mkdir(parents=True, exist_ok=True)
        if force:
            for p in self.results.glob("*.parquet"):
                p.unlink()

    def pending(self) -> list[int]:
        """Chunks without a whole file, or whose instances could not run (retried)."""
        todo = []
        for k in range(len(self.plan)):
            f = self.chunk_file(k)
            try:
                errors = pq.read_table(f, columns=["verdict"]).column("verdict").to_pylist()
            except (OSError, pa.ArrowInvalid):
                todo.append(k)
                continue
            if "error" in errors:
                todo.append(k)
        return todo

    def write_chunk(self, k: int, rows: list[dict[str, Any]]) -> None:
        table = pa.Table.from_pylist(rows, schema=self.schema)
        _write_atomic(self.chunk_file(k), lambda p: pq.write_table(table, p))

    def read(self) -> pa.Table:
        """Every written row, ordered by instance."""
        files = sorted(self.results.glob("chunk-*.parquet"))
        if not files:
            return self.schema.empty_table()
        t = pa.concat_tables([pq.read_table(f, schema=self.schema) for f in files])
        return t.sort_by("instance")

    def write_manifest(self, info: dict[str, Any]) -> None:
        spec = self.spec
        d = {
            "spec_name": spec.name,
            "spec_source": spec.source,
            "spec_digest": spec.digest,
            "spec_text": spec.text,
            "instances": spec.instances,
            "chunk": self.chunk,
            "lockstep": spec.lockstep,
            "chunks": len(self.plan),
            "host": socket.gethostname(),
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            **info,
        }
        path = self.out / MANIFEST
        _write_atomic(path, lambda p: p.write_text(json.dumps(d, indent=2) + "\n", "utf-8"))

"""What one drive-hour costs to keep: a CSV upload processed, everything it left counted.

    python -m bench.storage [--minutes 60] [--output docs/storage.md]

A simulated 4-wheel drive of `--minutes` is uploaded as CSV (wheel,counter) to a real server on
127.0.0.1 and processed. Then the data directory is measured: the database (its rows, from
SQLite's own page accounting after a VACUUM) and the blob store by kind (originals, raw events,
speeds). The baseline, in the same run, is the same drive stored as before the blob store: the
raw events, the speed and the results as .npz in the database, the original as sent.
"""

from __future__ import annotations

import argparse
import io
import shutil
import sqlite3
import tempfile
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from app.core.config import Settings
from app.drives import csvpack, ingest, packed, results, storage
from app.pipeline._report import emit
from bench.localserver import local_server
from bench.service import write_drive_csv

MB = 1e6


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.storage", description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    hours = args.minutes / 60
    with tempfile.TemporaryDirectory(prefix="tpms-storage-") as tmp:
        data_dir = Path(tmp) / "data"
        csv = Path(tmp) / "drive.csv"
        write_drive_csv(csv, args.minutes, seed=500)
        with local_server(data_dir) as served, served.client(timeout=600) as api:
            vehicle = api.post(
                "/api/vehicles", json={"name": "storage", "teeth": 48, "clock_period_s": 4e-7}
            ).json()
            with csv.open("rb") as fh:
                made = api.post(
                    f"/api/vehicles/{vehicle['id']}/drives", files={"file": (csv.name, fh)}
                )
            assert made.status_code == 202, made.text
            drive_id = made.json()["id"]
            while (status := api.get(f"/api/drives/{drive_id}").json()["status"]) not in (
                "done",
                "failed",
            ):
                time.sleep(0.5)
            assert status == "done", status
            _wait_compacted(data_dir)
        now = _measure(data_dir)
        before = _before(data_dir, csv.stat().st_size, now)
        codec = _codec_timings(csv, Path(tmp))
    rows = [
        (
            "database: results (packed now, .npz before), judgements, metadata",
            now["db"],
            before["db_rest"],
        ),
        ("database: raw events (.npz, before)", 0.0, before["db_raw"]),
        ("database: 240 Hz speed (.npz, before)", 0.0, before["db_uniform"]),
        ("blob store: raw events, packed", now["events"], 0.0),
        ("blob store: 240 Hz speed, packed", now["uniform"], 0.0),
        (
            "original upload (CSV columns now, as sent before)",
            now["originals"],
            before["original"],
        ),
    ]
    total_now = sum(r[1] for r in rows)
    total_before = sum(r[2] for r in rows)
    lines = [
        "# Storage per drive-hour",
        "",
        f"`python -m bench.storage --minutes {args.minutes:g}` on this machine, "
        f"{datetime.now():%Y-%m-%d}: a simulated {args.minutes:g}-minute 4-wheel drive uploaded "
        f"as CSV ({csv_mb(before['original'])} MB) and processed. MB per drive-hour; "
        "'before' is the same drive in the layout before the blob store, measured in the same "
        "run.",
        "",
        "| what | now | before |",
        "|---|---:|---:|",
        *(f"| {name} | {n / hours / MB:.1f} | {b / hours / MB:.1f} |" for name, n, b in rows),
        f"| **everything** | **{total_now / hours / MB:.1f}** | **{total_before / hours / MB:.1f}**"
        " |",
        f"| **of which the database** | **{now['db'] / hours / MB:.1f}** | "
        f"**{(before['db_rest'] + before['db_raw'] + before['db_uniform']) / hours / MB:.1f}** |",
        "",
        "The original is kept zstd-compressed as it arrives "
        f"({codec['zstd_bytes'] / hours / MB:.1f} MB per drive-hour) and moved to its columns "
        "by the worker once its drive is done (`app/drives/csvpack.py`). Seconds per drive-hour, "
        f"median of {REPEATS} runs in this process:",
        "",
        "| step | CSV columns | zstd (level 3) | ratio |",
        "|---|---:|---:|---:|",
        *(
            f"| {step} | {codec[k] / hours:.2f} | {codec['zstd_' + k] / hours:.2f} | "
            f"{codec[k] / codec['zstd_' + k]:.1f} |"
            for step, k in (("keep (pack, checked)", "pack_s"), ("read back", "unpack_s"))
        ),
        "",
    ]
    emit("\n".join(lines), args.output)
    return 0


REPEATS = 3


def _wait_compacted(data_dir: Path, timeout_s: float = 300.0) -> None:
    """Until the worker has moved the original to its final key (just after `done`)."""
    originals = data_dir / "blobs" / storage.ORIGINALS_PREFIX
    deadline = time.monotonic() + timeout_s
    while any(p.suffix == ".zst" for p in originals.rglob("*")):
        if time.monotonic() > deadline:
            raise SystemExit("the original was not compacted in time")
        time.sleep(0.2)


def _codec_timings(csv: Path, tmp: Path) -> dict[str, float]:
    """The CSV codec against zstd on the same file: medians of `REPEATS` runs."""
    data = csv.read_bytes()
    zstd = pa.Codec("zstd", compression_level=3)
    runs: dict[str, list[float]] = {}

    def timed(name: str, step) -> Any:
        started = time.perf_counter()
        out = step()
        runs.setdefault(name, []).append(time.perf_counter() - started)
        return out

    packed_path = tmp / "columns.bin"
    for _ in range(REPEATS):
        with packed_path.open("wb") as out:
            assert timed("pack_s", lambda out=out: csvpack.pack_file(csv, out))
        with packed_path.open("rb") as fh:
            back = timed("unpack_s", lambda fh=fh: b"".join(csvpack.unpack(fh)))
        assert back == data, "byte for byte"
        compressed = timed("zstd_pack_s", lambda: zstd.compress(data, asbytes=True))
        timed(
            "zstd_unpack_s",
            lambda compressed=compressed: zstd.decompress(
                compressed, decompressed_size=len(data), asbytes=True
            ),
        )
    timings = {name: float(np.median(values)) for name, values in runs.items()}
    timings["zstd_bytes"] = float(len(compressed))
    return timings


def csv_mb(size: float) -> str:
    return f"{size / MB:.0f}"


def _measure(data_dir: Path) -> dict[str, float]:
    """The database's pages in use after a VACUUM, and the blob store's bytes by prefix."""
    copy = data_dir / "measure.sqlite3"
    shutil.copy(data_dir / "tpms.sqlite3", copy)
    with sqlite3.connect(copy) as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    with sqlite3.connect(copy, isolation_level=None) as db:
        db.execute("VACUUM")
    sizes = {"db": float(copy.stat().st_size)}
    copy.unlink()
    blobs = data_dir / "blobs"
    for name, prefix in (
        ("originals", storage.ORIGINALS_PREFIX),
        ("events", storage.EVENTS_PREFIX),
        ("uniform", storage.UNIFORM_PREFIX),
    ):
        sizes[name] = float(
            sum(p.stat().st_size for p in (blobs / prefix).rglob("*") if p.is_file())
        )
    return sizes


def _before(data_dir: Path, original_bytes: int, now: dict[str, float]) -> dict[str, float]:
    """The same drive as the layout before stored it: .npz in the database, the original as
    sent (the rest of the database as now)."""
    settings = Settings(data_dir=data_dir)
    blobs = storage.wheel_blobs(settings)
    with sqlite3.connect(data_dir / "tpms.sqlite3") as db:
        keys = db.execute("SELECT raw_key, uniform_key FROM drive_wheel").fetchall()
        packed_results = [r for (r,) in db.execute("SELECT results FROM drive_wheel")]
    # The results as .npz, as they were stored before they were packed too.
    npz_results = sum(_npz_size(r) for r in packed_results)
    raw = uniform = 0
    for raw_key, uniform_key in keys:
        events = ingest.decode_events(blobs.get(raw_key))
        raw += len(ingest.to_npz(events, counter_bits=16))
        speed = results.read_part(blobs.get(uniform_key), results.UniformSpeed)
        assert speed is not None
        uniform += len(results.to_blob(speed))
    return {
        "db_rest": now["db"] - sum(len(r) for r in packed_results) + npz_results,
        "db_raw": float(raw),
        "db_uniform": float(uniform),
        "original": float(original_bytes),
    }


def _npz_size(blob: bytes) -> int:
    buffer = io.BytesIO()
    np.savez(buffer, **packed.unpack(blob))  # type: ignore[arg-type]
    return len(buffer.getvalue())


if __name__ == "__main__":
    raise SystemExit(main())

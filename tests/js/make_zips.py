"""Zip archives for the browser zip reader's unit tests (tests/js/zip.test.mjs), written by
Python's zipfile as an archiver would write them: `python3 make_zips.py DIR`."""

import sys
import zipfile
from pathlib import Path

A_CSV = b"wheel,counter\nFL,1\nFL,2\n" * 50
B_CSV = b"wheel,counter\nRR,7\n"
WHEN = (2026, 12, 18, 9, 0, 0)


def member(zf: zipfile.ZipFile, name: str, data: bytes, method: int) -> None:
    info = zipfile.ZipInfo(name, date_time=WHEN)
    info.compress_type = method
    zf.writestr(info, data)


def write(out: Path) -> None:
    with zipfile.ZipFile(out / "campaign.zip", "w") as zf:
        member(zf, "day1/", b"", zipfile.ZIP_STORED)
        member(zf, "day1/a.csv", A_CSV, zipfile.ZIP_DEFLATED)
        member(zf, "day1/b.csv", B_CSV, zipfile.ZIP_STORED)
        member(zf, "__MACOSX/day1/._a.csv", b"\0\5\26\7", zipfile.ZIP_STORED)
        member(zf, "day1/.DS_Store", b"\0\0\0\1Bud1", zipfile.ZIP_STORED)
    # zip64 as an archiver writes it past 4 GB or 65535 entries: sizes and offsets in the extra
    # fields, the directory's end in a zip64 record (zipfile's limits lowered to get there).
    limits = zipfile.ZIP64_LIMIT, zipfile.ZIP_FILECOUNT_LIMIT
    zipfile.ZIP64_LIMIT, zipfile.ZIP_FILECOUNT_LIMIT = 100, 1
    try:
        with zipfile.ZipFile(out / "zip64.zip", "w", allowZip64=True) as zf:
            member(zf, "a.csv", A_CSV, zipfile.ZIP_DEFLATED)
            member(zf, "b.csv", B_CSV, zipfile.ZIP_STORED)
    finally:
        zipfile.ZIP64_LIMIT, zipfile.ZIP_FILECOUNT_LIMIT = limits
    # One flipped byte in a stored member: only its CRC-32 can tell.
    good = (out / "campaign.zip").read_bytes()
    at = good.index(B_CSV) + 5
    (out / "damaged.zip").write_bytes(good[:at] + bytes([good[at] ^ 0x01]) + good[at + 1 :])
    (out / "not-a.zip").write_bytes(b"wheel,counter\nFL,1\n")
    (out / "a.csv").write_bytes(A_CSV)
    (out / "b.csv").write_bytes(B_CSV)


if __name__ == "__main__":
    write(Path(sys.argv[1]))

"""The roofline of data streamed from disk (issue 31, proof: case 10): the
floor counts the bytes read from disk at the disk's read bandwidth, measured
by a cold read of a file, when the data does not fit in memory."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

BENCHES = Path(__file__).resolve().parent.parent / "benches"
sys.path.insert(0, str(BENCHES))

from harness import (  # noqa: E402
    Bench,
    DISK_CAP_BYTES,
    CaseResult,
    Contender,
    DiskRead,
    Measured,
    Work,
    attach_roofline,
    disk_read_bandwidth,
    io_read_bytes,
)
from report import table_rows, case_json  # noqa: E402


def _case(seconds: float) -> CaseResult:
    c = Contender("fbsfast", None, "fbsfast")
    c.measured, c.runs = Measured(seconds, [seconds], 0.0), 1
    return CaseResult("10", "streamed", 1024, {}, 0, [c], "fbsfast", "fbsfast")


def test_data_streamed_from_disk_has_a_disk_bound_floor():
    # 10 MB of memory traffic, no flops worth counting, 2 GB read from a 0.5 GB/s disk: 4 s, the disk's
    bench = Bench(quick=True, repeat=1, threads=1)
    res = _case(5.0)
    disk = DiskRead(0.5e9, 1 << 30, 1 << 30, True, "B.h5")
    attach_roofline(res, bench, Work(10e6, 1e3, "test"), disk_bytes=2e9, disk=disk)
    lim = res.limit
    assert lim["bound"] == "disk" and lim["disk_s"] == 4.0 and lim["floor_seconds"] == 4.0
    assert lim["fbsfast_over_floor"] == 5.0 / 4.0 and lim["disk_read_GBps"] == 0.5
    assert "2,000 MB read from disk / 0.50 GB/s measured cold read = 4.0000 s" in res.notes[-1]
    assert table_rows(case_json(res))[-1][:2] == ["limit: roofline (disk-bound)", "4.0000"]
    # data that fits in memory: no disk term, the memory/compute floor as before
    fits = _case(5.0)
    attach_roofline(fits, bench, Work(10e6, 1e3, "test"), disk_bytes=0.0, disk=disk)
    assert fits.limit["bound"] == "memory" and fits.limit["floor_seconds"] < 1.0


def _fs_type(path: Path) -> str:
    """The file system type of the mount holding ``path`` (/proc/mounts)."""
    best, kind = "", ""
    for line in Path("/proc/mounts").read_text().splitlines():
        _, mnt, fs = line.split()[:3]
        if str(path.resolve()).startswith(mnt) and len(mnt) > len(best):
            best, kind = mnt, fs
    return kind


def test_the_disk_bandwidth_comes_from_a_cold_read(tmp_path):
    p = tmp_path / "big.bin"
    p.write_bytes(np.random.default_rng(0).bytes(64 << 20))
    d = disk_read_bandwidth(p, repeat=1)       # a small file: a large scratch file beside it is read
    assert d.nbytes == DISK_CAP_BYTES and d.bytes_per_s > 0 and d.path != str(p)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["big.bin"]      # the scratch file removed
    assert d.cold == (d.from_disk is not None and d.from_disk >= 0.9 * d.nbytes)
    if io_read_bytes() is not None and _fs_type(tmp_path) not in ("tmpfs", "ramfs", "overlay"):
        # a file on a disk: its pages were dropped, /proc/self/io saw the bytes come from storage
        assert d.cold, d

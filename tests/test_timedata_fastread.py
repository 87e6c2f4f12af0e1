"""The HDF5 time-data reader that takes chunks straight from the file
(``io.timedata._ChunkReader``): bit for bit what h5py reads, Fletcher-32 as
HDF5 computes it, h5py taken where the layout is not the documented one, a
corrupt chunk named."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import fbsfast
import fbsfast.io as io
from fbsfast import _core, measure


def _record(tmp_path, n_ch, n, dtype, chunk, seed=0, name="t.h5"):
    x = np.random.default_rng(seed).standard_normal((n_ch, n)).astype(dtype)
    td = fbsfast.TimeData(x, [f"{i + 1}:+X" for i in range(n_ch)], 1000.0, quantities="acceleration")
    p = tmp_path / name
    io.write_timedata_hdf5(p, td, chunk_samples=chunk)
    return p, x


def _h5py(p, a, b):
    with h5py.File(p, "r") as h:
        return h["time/data"][:, a:b]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("chunk", [1, 7, 128, 1000, 4096])
def test_fast_read_equals_h5py_bit_for_bit(tmp_path, dtype, chunk):
    n = 3001  # not a multiple of any chunk: a partial last chunk
    p, x = _record(tmp_path, 5, n, dtype, chunk)
    with io.open_timedata_hdf5(p) as lazy:
        assert lazy._store._fast is not None  # the documented layout takes the fast path
        for a, b in [(0, n), (0, 1), (3, 1000), (999, 1001), (n - 5, n), (1234, 2999), (min(chunk, n - 1), min(n, 2 * chunk))]:
            got = lazy.read(a, b)
            ref = _h5py(p, a, b)
            assert got.dtype == ref.dtype and got.shape == ref.shape
            assert got.tobytes() == ref.tobytes(), (a, b)
        # blocks with overlap (the streaming path: read_into strided rows)
        for k, blk in enumerate(lazy.blocks(700, 300, partial=True)):
            assert blk.tobytes() == np.ascontiguousarray(x[:, k * 400:k * 400 + 700]).tobytes()


@pytest.mark.parametrize("n", [1, 2, 3, 31, 32, 33, 1023, 4096, 100_001])
def test_fletcher32_equals_hdf5s(tmp_path, n):
    """The checksum HDF5 stored after each chunk (the raw chunk read with read_direct_chunk) is ours,
    on odd and even byte counts (uint8 data: any length) and on all-0xff data (sums divisible by 65535)."""
    rng = np.random.default_rng(n)
    for data in (rng.integers(0, 256, n, dtype=np.uint8), np.full(n, 255, np.uint8), np.zeros(n, np.uint8)):
        p = tmp_path / "c.h5"
        with h5py.File(p, "w") as h:
            h.create_dataset("d", data=data, chunks=(n,), fletcher32=True)
        with h5py.File(p, "r") as h:
            _, raw = h["d"].id.read_direct_chunk((0,))
        raw = np.frombuffer(raw, np.uint8)
        stored = int(raw[-4:].view("<u4")[0])
        assert _core.fletcher32(np.ascontiguousarray(raw[:-4])) == stored
        assert _core.fletcher32_matches(np.ascontiguousarray(raw[:-4]), stored)
        assert not _core.fletcher32_matches(np.ascontiguousarray(raw[:-4]), stored ^ 0x10000)


def _write_raw(p, x, **kw):
    """A /time group as write_timedata_hdf5 writes it, but /time/data with other storage options."""
    with h5py.File(p, "w") as h:
        g = h.create_group("time")
        g.attrs["format"] = np.bytes_("fbsfast-time-1")
        g.attrs["fs"] = 1000.0
        g.attrs["start"] = 0.0
        g.create_dataset("data", data=x, **kw)
        n = x.shape[0]
        g.create_dataset("channels", data=np.array([f"{i + 1}:+X".encode() for i in range(n)]))
        g.create_dataset("quantities", data=np.array([b"force"] * n))
        g.create_dataset("units", data=np.array([b"N"] * n))


@pytest.mark.parametrize("kw", [
    dict(chunks=(4, 100), compression="gzip"),                  # compressed
    dict(chunks=(4, 100), shuffle=True, fletcher32=True),       # shuffled
    dict(chunks=(4, 100), scaleoffset=3),                       # scale-offset
    dict(chunks=(2, 100), fletcher32=True),                     # chunks not across every channel
    dict(),                                                     # contiguous
])
def test_other_layouts_fall_back_to_h5py(tmp_path, kw):
    x = np.random.default_rng(1).standard_normal((4, 1050))
    p = tmp_path / "o.h5"
    _write_raw(p, x, **kw)
    with io.open_timedata_hdf5(p) as lazy:
        assert lazy._store._fast is None
        assert lazy.read(17, 1040).tobytes() == _h5py(p, 17, 1040).astype(lazy.dtype).tobytes()
        blocks = list(lazy.blocks(300, 100, partial=True))
        assert blocks[1].tobytes() == _h5py(p, 200, 500).astype(lazy.dtype).tobytes()


def test_a_chunk_never_written_falls_back_to_h5py(tmp_path):
    """HDF5 gives the fill value for a chunk not in the file: h5py reads such a dataset."""
    x = np.random.default_rng(2).standard_normal((4, 1050))
    p = tmp_path / "u.h5"
    _write_raw(p, x, chunks=(4, 100), fletcher32=True)
    with h5py.File(p, "r+") as h:
        del h["time/data"]
        d = h["time"].create_dataset("data", shape=x.shape, dtype=x.dtype, chunks=(4, 100), fletcher32=True)
        d[:, :500] = x[:, :500]
    with io.open_timedata_hdf5(p) as lazy:
        assert lazy._store._fast is None
        got = lazy.read(0, 1050)
    np.testing.assert_array_equal(got[:, :500], x[:, :500])
    np.testing.assert_array_equal(got[:, 500:], 0.0)


def test_a_filter_skipped_chunk_is_read_unchecked(tmp_path):
    """A chunk whose filter mask says Fletcher-32 was skipped has no checksum: read as it is."""
    p, x = _record(tmp_path, 3, 300, np.float64, 100)
    with h5py.File(p, "r+") as h:
        h["time/data"].id.write_direct_chunk((0, 100), np.ascontiguousarray(x[:, 100:200] * 2).tobytes(),
                                             filter_mask=1)
    with io.open_timedata_hdf5(p) as lazy:
        assert lazy._store._fast is not None
        assert lazy.read(0, 300).tobytes() == _h5py(p, 0, 300).tobytes()
        np.testing.assert_array_equal(lazy.read(150, 160), 2 * x[:, 150:160])


def test_a_corrupt_chunk_is_named(tmp_path):
    """One byte flipped in the file's samples: the fast reader names the file, the dataset and the chunk,
    as h5py's read refuses it too."""
    p, x = _record(tmp_path, 4, 1000, np.float32, 128)
    with h5py.File(p, "r") as h:
        info = h["time/data"].id.get_chunk_info_by_coord((0, 384))   # chunk 3: samples 384:512
    raw = bytearray(p.read_bytes())
    raw[info.byte_offset + 100] ^= 0x04
    p.write_bytes(bytes(raw))
    with pytest.raises(OSError):
        _h5py(p, 384, 512)
    with io.open_timedata_hdf5(p) as lazy:
        assert lazy.read(0, 384).tobytes() == np.ascontiguousarray(x[:, :384]).tobytes()  # the others read
        with pytest.raises(ValueError, match=r"t\.h5: /time/data chunk 3 \(samples 384:512\) fails its "
                                             "Fletcher-32 checksum"):
            lazy.read(300, 400)
        with pytest.raises(ValueError, match="chunk 3"):
            measure.spectra(lazy, references=[0], nperseg=128, chunk_bytes=4 * 4 * 256)


def test_a_truncated_file_is_named(tmp_path):
    p, _ = _record(tmp_path, 4, 1000, np.float64, 128)
    lazy = io.open_timedata_hdf5(p)
    try:
        with h5py.File(p, "r") as h:
            last = h["time/data"].id.get_chunk_info_by_coord((0, 896)).byte_offset
        with open(p, "r+b") as f:
            f.truncate(last + 10)
        with pytest.raises(ValueError, match="chunk 7 .* cut short: truncated file"):
            lazy.read(900, 1000)
    finally:
        lazy.close()


def test_streamed_spectra_from_the_fast_reader_equal_the_in_memory_ones(tmp_path):
    """float32 and float64, chunks not matching the streaming blocks: the same estimates as in memory."""
    for dtype in (np.float32, np.float64):
        p, x = _record(tmp_path, 6, 20_000, dtype, 333, name=f"s{np.dtype(dtype).itemsize}.h5")
        with io.open_timedata_hdf5(p) as lazy:
            assert lazy._store._fast is not None
            got = measure.spectra(lazy, references=[0, 1], nperseg=512, chunk_bytes=6 * 4 * 3000)
        ref = measure.spectra(x, 1000.0, references=[0, 1], nperseg=512)
        assert got.n_averages == ref.n_averages
        np.testing.assert_allclose(got.G_yx, ref.G_yx, rtol=1e-12, atol=0)
        np.testing.assert_allclose(got.G_xx, ref.G_xx, rtol=1e-12, atol=0)
        np.testing.assert_allclose(got.G_yy, ref.G_yy, rtol=1e-12, atol=0)


@pytest.mark.parametrize("ov", [0, 300])
def test_blocks_reusing_two_buffers_equal_the_slices(tmp_path, ov):
    """reuse=True: the blocks take turns in two buffers (block k's memory is block k + 2's) and each equals
    the in-memory slice when it is yielded; the partial rest too."""
    p, x = _record(tmp_path, 4, 5000, np.float32, 256)
    with io.open_timedata_hdf5(p) as lazy:
        got = []
        for blk in lazy.blocks(700, ov, partial=True, reuse=True):
            assert not blk.flags.writeable
            got.append((blk.copy(), blk))
        step = 700 - ov
        for k, (copy, _) in enumerate(got):
            np.testing.assert_array_equal(copy, x[:, k * step:k * step + 700])
        whole = [b for _, b in got if b.shape[1] == 700]
        assert np.shares_memory(whole[0], whole[2]) and not np.shares_memory(whole[0], whole[1])


@pytest.mark.parametrize("reuse", [False, True])
def test_blocks_of_a_time_span_and_a_selection_of_the_file(tmp_path, reuse):
    """A span (samples start:stop of the file, read into place) and a channel selection (read whole rows,
    cut after): each block equals the in-memory slice."""
    p, x = _record(tmp_path, 5, 6000, np.float64, 500)
    with io.open_timedata_hdf5(p) as lazy:
        span = lazy.samples(123, 5000)
        for k, blk in enumerate(span.blocks(800, 200, reuse=reuse)):
            np.testing.assert_array_equal(blk, x[:, 123 + k * 600:123 + k * 600 + 800])
        two = lazy.select(["4:+X", "2:+X"])
        for k, blk in enumerate(two.blocks(800, 200, reuse=reuse)):
            np.testing.assert_array_equal(blk, x[[3, 1], k * 600:k * 600 + 800])

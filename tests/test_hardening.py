"""Hardening found by adversarial testing: no abort, no hang, no silently
wrong or partial result. Each test here failed before its fix."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

import fbsfast
from fbsfast import _core
from fbsfast import io as fio
from fbsfast.app.cli import main

ROOT = Path(__file__).resolve().parents[1]


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _fbsfast_threads() -> int:
    return sum(1 for t in Path("/proc/self/task").iterdir()
               if (t / "comm").read_text().strip().startswith("fbsfast-"))


# ---------------------------------------------------------------------------
# 1. workspaces too large for the machine: MemoryError, before any work
# ---------------------------------------------------------------------------

def test_too_large_workspaces_are_memory_errors_in_every_kernel():
    code = textwrap.dedent("""
        import numpy as np, scipy.sparse, fbsfast
        big = np.broadcast_to(np.ones((1, 1, 1), complex), (1, 10**5, 10**5))
        calls = {
            "svd": lambda: fbsfast.svd(big, compute_uv=False),
            "cmif": lambda: fbsfast.cmif(big),
            "interface_diagnostics": lambda: fbsfast.interface_diagnostics(big, scipy.sparse.eye(10**5)),
            "kernel": lambda: fbsfast.kernel(big[:, :1], big, big[:, :, :1]),
            "smooth": lambda: fbsfast.smooth(np.ones((2, 10**5, 1), complex), 1),
        }
        for name, f in calls.items():
            try:
                f()
            except MemoryError as e:
                assert "bytes" in str(e), (name, e)
            else:
                raise SystemExit(f"{name}: no MemoryError")
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=300)
    assert res.returncode == 0 and "ok" in res.stdout, res.stdout + res.stderr[-3000:]


# ---------------------------------------------------------------------------
# 3. SVD paths scale extreme lines (as LAPACK does)
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("s", [1e-170, 1e-300, 1e160, 1e290])
def test_svd_pinv_and_truncated_coupling_of_extreme_magnitudes(s):
    rng = np.random.default_rng(4)
    A = crandn(rng, 3, 4, 3)
    ref = np.linalg.svd(A, compute_uv=False)
    assert rel(fbsfast.svd(A * s, compute_uv=False) / s, ref) < 1e-12
    U, S, Vh = fbsfast.svd(A * s)
    assert rel((U * S[:, None, :]) @ Vh / s, A) < 1e-12
    assert rel(fbsfast.pinv(A * s) * s, np.linalg.pinv(A)) < 1e-10        # rectangular: the SVD path
    C = crandn(rng, 3, 4, 4)
    assert rel(fbsfast.pinv(C * s, rank=3) * s, fbsfast.pinv(C, rank=3)) < 1e-10
    x, y = crandn(rng, 3, 2, 4), crandn(rng, 3, 4, 2)
    assert rel(fbsfast.kernel(x, C * s, y, rank=3) * s, fbsfast.kernel(x, C, y, rank=3)) < 1e-10
    Ya, Yb = crandn(rng, 3, 4, 4), crandn(rng, 3, 4, 4)
    Ya, Yb = Ya + Ya.transpose(0, 2, 1), Yb + Yb.transpose(0, 2, 1)
    Bu = fbsfast.signed_boolean([(1, 4), (2, 5), (3, 6)], 8)
    want = fbsfast.lm_fbs([Ya, Yb], Bu, rank=2)
    got = fbsfast.lm_fbs([Ya * s, Yb * s], Bu, rank=2) / s
    assert rel(got, want) < 1e-10
    sv = fbsfast.interface_diagnostics([Ya * s, Yb * s], Bu).singular_values / s
    assert rel(sv, fbsfast.interface_diagnostics([Ya, Yb], Bu).singular_values) < 1e-12


# ---------------------------------------------------------------------------
# 4. conditioning and synthesis at the ends of the floating-point range
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("s", [1e77, 1e160, 1e-80, 1e-160])
def test_symmetrise_is_scale_invariant(s):
    rng = np.random.default_rng(5)
    H = crandn(rng, 40, 3, 3)
    H = H + 0.9 * H.transpose(0, 2, 1)
    want = fbsfast.symmetrise(H, bands=2)
    got = fbsfast.symmetrise(H * s, bands=2) / s
    assert np.all(np.isfinite(got)) and rel(got, want) < 1e-12
    r = fbsfast.reciprocity(H * s)
    assert np.allclose(r.coherence, fbsfast.reciprocity(H).coherence, rtol=1e-12)


@pytest.mark.parametrize("s", [1e155, 1e-160])
def test_smooth_is_scale_invariant(s):
    rng = np.random.default_rng(6)
    H = crandn(rng, 30, 5, 2)
    want = fbsfast.smooth(H, 1)
    got = fbsfast.smooth(H * s, 1)
    assert np.all(np.isfinite(got.H)) and rel(got.H / s, want.H) < 1e-10
    assert rel(got.singular_values / s, want.singular_values) < 1e-10


def test_overflowing_synthesis_transform_and_idms_are_errors():
    d = np.full((2, 1), 1e300 + 0j)
    L = np.full((2, 1), 1e10)
    with pytest.raises(ValueError, match="overflowed"):
        _core.modal_sum(L, np.ascontiguousarray(L.T), d, 1)
    y = np.full((2, 2, 2), 1e300 + 0j)
    with pytest.raises(ValueError, match="overflowed"):
        _core.sandwich(y, np.array([0, 1]), np.full((1, 2), 1e10 + 0j), np.array([0, 1]), None, 1)
    with pytest.raises(ValueError, match="too far from the virtual point"):
        _core.rigid_idms(np.array([[1e308, -1.5e308, 1.5e308]]), np.array([[0.0, 0.6, 0.8]]), [False],
                         (0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))


def test_a_one_by_one_symmetrise_checks_for_nan():
    H = np.ones((4, 1, 1), complex)
    H[2, 0, 0] = np.nan
    with pytest.raises(fbsfast.NonFiniteError, match="line 2"):
        fbsfast.symmetrise(H)


# ---------------------------------------------------------------------------
# 5, 6. corrupt and truncated files
# ---------------------------------------------------------------------------

def _small_frf():
    rng = np.random.default_rng(7)
    return fbsfast.FRF([1.0, 2.5], crandn(rng, 2, 3, 2), ["1:+X", "mic:S", "7:+RY"], ["1:+X", "2:+Z"],
                       "mobility")


FLIP = textwrap.dedent("""
    import os, sys, numpy as np
    from fbsfast import io
    path, start, stop = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    raw = open(path, "rb").read()
    ref = io.read(path)
    stem, suffix = os.path.splitext(path)
    flipped = stem + "_flipped" + suffix
    for k in range(start, stop):
        bad = bytearray(raw)
        bad[k] ^= 0xFF
        open(flipped, "wb").write(bytes(bad))
        print(k, flush=True)
        try:
            frf = io.read(flipped)
        except ValueError:
            continue
        same = (frf.outputs == ref.outputs and frf.inputs == ref.inputs and frf.quantity == ref.quantity
                and np.array_equal(frf.freq, ref.freq) and np.array_equal(frf.data, ref.data))
        if not same:
            print("DIFFERENT", k, flush=True)
            raise SystemExit(1)
    print("done", flush=True)
""")


@pytest.mark.parametrize("fmt", ["h5", "uff", "uff58b", "npz"])
def test_every_byte_flipped_reads_the_same_or_is_refused(tmp_path, fmt):
    frf = _small_frf()
    path = tmp_path / ("frf." + ("uff" if fmt.startswith("uff") else fmt))
    if fmt == "h5":
        fio.write_hdf5(path, frf)
    elif fmt == "npz":
        fio.write_npz(path, frf)
    else:
        fio.write_uff(path, frf, binary=fmt == "uff58b")
    size = path.stat().st_size
    script = tmp_path / "flip.py"
    script.write_text(FLIP)
    # a hang in a library is caught by the timeout of the child that reads
    res = subprocess.run([sys.executable, str(script), str(path), "0", str(size)],
                         capture_output=True, text=True, cwd="/", timeout=600)
    last = res.stdout.strip().splitlines()[-1:] or ["nothing"]
    assert res.returncode == 0 and last == ["done"], f"byte {last}: {res.stdout[-300:]} {res.stderr[-2000:]}"


@pytest.mark.parametrize("binary", [False, True])
def test_a_uff_file_cut_at_a_dataset_boundary_is_refused(tmp_path, binary):
    frf = _small_frf()
    path = tmp_path / "frf.uff"
    fio.write_uff(path, frf, binary=binary)
    raw = path.read_bytes()
    ends = [i + 7 for i in range(len(raw)) if raw[i:i + 7] == b"    -1\n"]
    # every dataset closes with a second '    -1' record: cut after one of them
    cut = tmp_path / "cut.uff"
    for end in ends[1::2][:-1]:
        cut.write_bytes(raw[:end])
        with pytest.raises(ValueError, match="announces 6 FRF datasets but holds|truncated"):
            fio.read_uff(cut)


# ---------------------------------------------------------------------------
# 7. --force clears what the manifest no longer describes
# ---------------------------------------------------------------------------

JOB = """
[job]
outputs = ["B/mic:reri:S"]
inputs = ["A/ti_l:INP:+Z"]
formats = ["npz"]
info = false
[dataset]
size = "S"
{variants}
"""


def test_force_leaves_no_stale_results(tmp_path, capsys):
    a = tmp_path / "a.toml"
    a.write_text(JOB.format(variants='[variants.grid]\n"stiffness.GUIL" = [5e4, 1e5, 2e5]\n"loss_factor" = [0.0, 0.1]'))
    run = tmp_path / "run"
    assert main(["couple", str(a), "--out", str(run), "--quiet"]) == 0
    assert len(list(run.glob("v*.npz"))) == 6
    (run / "notes.txt").write_text("mine")
    # job b: one variant that starts (its files and labels are fine) and fails (a NaN at the interface)
    fA = fbsfast.FRF([1.0, 2.0, 3.0], np.ones((3, 2, 2)) + np.eye(2), ["1:+X", "2:+X"], ["1:+X", "2:+X"])
    dB = np.ones((3, 1, 1), complex)
    dB[1] = np.nan
    fio.write_npz(tmp_path / "fa.npz", fA)
    fio.write_npz(tmp_path / "fb.npz", fbsfast.FRF([1.0, 2.0, 3.0], dB, ["2:+X"], ["2:+X"]))
    b = tmp_path / "b.toml"
    b.write_text('[job]\noutputs = ["A/1:+X"]\ninputs = ["A/1:+X"]\nformats = ["npz"]\ninfo = false\n'
                 '[substructures.A]\npath = "fa.npz"\n[substructures.B]\npath = "fb.npz"\n'
                 '[[connections]]\na = "A"\na_dofs = ["2:+X"]\nb = "B"\nb_dofs = ["2:+X"]\n')
    assert main(["couple", str(b), "--out", str(run), "--quiet", "--force"]) == 1
    capsys.readouterr()
    man = json.loads((run / "manifest.json").read_text())
    assert [v["status"] for v in man["variants"]] == ["failed"]
    left = sorted(p.name for p in run.iterdir() if not p.name.startswith("."))
    # what a's run wrote is gone; the user's own file is not touched
    assert left == ["manifest.json", "notes.txt"], left


# ---------------------------------------------------------------------------
# 8. thread pools
# ---------------------------------------------------------------------------

@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc to count threads")
def test_thread_pools_are_reused_and_bounded():
    # in a child: the pools it starts must not stay in this test process
    code = textwrap.dedent("""
        import time, numpy as np, fbsfast
        from pathlib import Path
        def name(t):
            try:
                return (t / "comm").read_text().strip()
            except OSError:      # the thread exited between the listing and the read
                return ""
        def count():
            return sum(1 for t in Path("/proc/self/task").iterdir() if name(t).startswith("fbsfast-"))
        a = np.ones((8, 3, 3), complex) + np.eye(3)
        for t in range(1, 41):
            fbsfast.pinv(a, threads=t)
        deadline = time.monotonic() + 10
        while count() > 37 + 38 + 39 + 40 and time.monotonic() < deadline:
            time.sleep(0.05)   # the workers of dropped pools exit on their own
        print(count())
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=120)
    assert res.returncode == 0, res.stderr
    # at most the 4 most recent pools stay (37 + 38 + 39 + 40 workers), not 820
    assert int(res.stdout.split()[-1]) <= 37 + 38 + 39 + 40
    a = np.ones((8, 3, 3), complex) + np.eye(3)
    for bad in (2**62, 2**64, _core.MAX_THREADS + 1):
        with pytest.raises(ValueError, match=f"threads must be at most {_core.MAX_THREADS}"):
            fbsfast.pinv(a, threads=bad)


def test_an_absurd_thread_count_in_the_environment_is_refused(monkeypatch):
    monkeypatch.setenv("FBSFAST_NUM_THREADS", "10000")
    with pytest.raises(ValueError, match="FBSFAST_NUM_THREADS must be at most"):
        fbsfast.pinv(np.eye(2)[None])


# ---------------------------------------------------------------------------
# 9. job files: every value checked, with its key
# ---------------------------------------------------------------------------

BASE = ('[job]\noutputs = ["B/mic:reri:S"]\ninputs = ["A/ti_l:INP:+Z"]\n{job}\n[dataset]\nsize = "S"\n{rest}\n')

MUTATIONS = [
    ('formats = [["hdf5"]]', "", "job.formats[0]"),
    ("name = 1979-05-27T07:32:00Z", "", "job.name"),
    ('method = "PCA"', "", "job.method"),
    ("cond_limit = 0.5", "", "job.cond_limit"),
    ("rtol = -1.0", "", "job.rtol"),
    ("chunk_lines = 0", "", "job.chunk_lines"),
    ("", '[conditioning]\nsymmetrise = { method = "PCA" }', "conditioning.symmetrise.method"),
    ("", '[conditioning]\nsymmetrise = { substructures = ["b"] }', "conditioning.symmetrise.substructures"),
    ("", '[conditioning]\nsmooth = { n_components = "x" }', "conditioning.smooth.n_components"),
    ("", '[conditioning]\nsmooth = { energy = 2.0 }', "conditioning.smooth.energy"),
    ("", '[[connections]]\nname = [1]\na = "A"\na_dofs = ["FRLI1:+X"]', "connections[0].name"),
    ("", '[[connections]]\na = "A"\na_dofs = ["FRLI1:+X"]\ntype = "spring"\nk = -3.0', "connections[0].k"),
    ("", '[[connections]]\na = "A"\na_dofs = ["FRLI1:+X"]\ntype = "spring"\nk = 3.0\nloss_factor = "high"',
     "connections[0].loss_factor"),
    ("", '[[connections]]\na = "A"\na_dofs = ["FRLI1:+X"]\ntype = "bushing"\nfile = "k.npz"\nK = 3.0',
     "connections[0].K"),
    ("", '[[connections]]\na = "Q"\na_dofs = ["FRLI1:+X"]', "connections[0].a"),
    ("", '[variants.grid]\n"stiffness.GUIL" = [-1.0]', "stiffness.GUIL"),
    ("", '[variants]\nlist = [ { method = "lu" } ]', "method='lu' solves without truncation"),
]


@pytest.mark.parametrize("job, rest, key", MUTATIONS, ids=[m[2] for m in MUTATIONS])
def test_a_bad_job_value_exits_2_naming_its_key(tmp_path, capsys, job, rest, key):
    p = tmp_path / "job.toml"
    if "method" in rest and "lu" in rest:
        job = "rtol = 1e-10"
    p.write_text(BASE.format(job=job, rest=rest))
    code = main(["couple", str(p), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and key in err and "Traceback" not in err, err


def test_a_grid_too_large_is_refused_before_it_is_built(tmp_path, capsys):
    values = ", ".join(str(1e4 * (k + 1)) for k in range(8))
    grid = "\n".join(f'"stiffness.C{i}" = [{values}]' for i in range(10))     # 8^10 variants
    p = tmp_path / "job.toml"
    p.write_text(BASE.format(job="", rest="[variants.grid]\n" + grid))
    t0 = time.perf_counter()
    assert main(["couple", str(p), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    assert "1073741824 variants, more than the 100000" in capsys.readouterr().err
    assert time.perf_counter() - t0 < 10


def test_a_large_run_appends_to_a_journal_instead_of_rewriting_the_manifest(tmp_path, monkeypatch):
    from fbsfast.app.jobs import run as jrun

    monkeypatch.setattr(jrun, "SMALL_RUN", 2)       # a "large" run of 4 variants
    monkeypatch.setattr(jrun, "JOURNAL_COMPACT", 10)
    p = tmp_path / "job.toml"
    p.write_text(JOB.format(variants='[variants.grid]\n"stiffness.GUIL" = [5e4, 2e5]\n"loss_factor" = [0.0, 0.1]'))
    run = tmp_path / "run"
    writes = []
    real = jrun.Run.save

    def counting(self):
        writes.append(1)
        return real(self)

    monkeypatch.setattr(jrun.Run, "save", counting)
    assert main(["couple", str(p), "--out", str(run), "--quiet"]) == 0
    assert len(writes) == 3                      # start, before the first variant, the end (compaction)
    man = jrun.read_manifest(run)
    assert [v["status"] for v in man["variants"]] == ["done"] * 4
    assert not (run / jrun.JOURNAL).exists()
    # a journal left by a killed run is applied when the manifest is read
    rec = dict(man["variants"][1], status="failed", error="x")
    (run / jrun.JOURNAL).write_text(json.dumps(rec) + "\n" + '{"index": 2, "stat')   # last line cut
    assert [v["status"] for v in jrun.read_manifest(run)["variants"]] == ["done", "failed", "done", "done"]


# ---------------------------------------------------------------------------
# 10. small ones
# ---------------------------------------------------------------------------

def test_small_input_checks():
    from fbsfast.datasets import road_noise

    ds = road_noise("S")
    asm = ds.assembly()
    with pytest.raises(ValueError, match="given twice"):
        asm.couple(["A/FRLI1:+X", "A/FRLI1:-X"], ["A/ti_l:INP:+Z"])
    with pytest.raises(ValueError, match="at least one output and one input"):
        fbsfast.FRF([1.0], np.zeros((1, 0, 1)), [], ["1:+X"])
    with pytest.raises(ValueError, match=r"pair 0: DoF -1 is not one of the 3 DoFs"):
        fbsfast.signed_boolean([(-1, 0)], 3)
    with pytest.raises(ValueError, match=r"pair 0: DoF 5 is not one of the 3 DoFs"):
        fbsfast.signed_boolean([(5, 1)], 3)
    assert fbsfast.signed_boolean([(0, None), (1, -1)], 3).tolist() == [[1, 0, 0], [0, 1, 0]]
    with pytest.raises(ValueError, match="freq must be real"):
        fbsfast.FRF([1.0 + 1j], np.ones((1, 1, 1)), ["1:+X"], ["1:+X"])


def test_npz_reader_refuses_directories_and_odd_archives(tmp_path):
    with pytest.raises(ValueError, match="a directory"):
        fio.read_npz(tmp_path)
    frf = _small_frf()
    path = tmp_path / "a.npz"
    fio.write_npz(path, frf)
    raw = bytearray(path.read_bytes())
    # the compression method of every entry, 0 (stored) -> 99 (AES, which zipfile cannot read),
    # in the local headers and the central directory
    for sig, at in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        i = raw.find(sig)
        while i != -1:
            raw[i + at:i + at + 2] = (99).to_bytes(2, "little")
            i = raw.find(sig, i + 4)
    odd = tmp_path / "odd.npz"
    odd.write_bytes(bytes(raw))
    with pytest.raises(ValueError):
        fio.read_npz(odd)
    assert scipy.sparse.issparse(scipy.sparse.eye(2))   # (scipy imported for the memory test's child)


def _toml_table(base: dict, key: str | None = None, value: str | None = None) -> str:
    items = dict(base) if key is None else {**base, key: value}
    return "\n".join(f"{k} = {v}" for k, v in items.items())


def _schema_cases():
    """Every key of every job table × a wrong type and a misspelling."""
    from fbsfast.app.jobs.spec import SCHEMA

    job = {"outputs": '["B/mic:reri:S"]', "inputs": '["A/ti_l:INP:+Z"]'}
    conn = {"a": '"A"', "a_dofs": '["FRLI1:+X"]'}
    where = {  # the job file with the key set in its table
        "job": lambda k, v: f"[job]\n{_toml_table(job, k, v)}\n[dataset]\n",
        "dataset": lambda k, v: f"[job]\n{_toml_table(job)}\n[dataset]\n{k} = {v}\n",
        "substructures.NAME": lambda k, v: f"[job]\n{_toml_table(job)}\n[dataset]\n"
                                           f"[substructures.A]\n{k} = {v}\n",
        "connections[i]": lambda k, v: f"[job]\n{_toml_table(job)}\n[dataset]\n"
                                       f"[[connections]]\n{_toml_table(conn, k, v)}\n",
        "conditioning.symmetrise": lambda k, v: f"[job]\n{_toml_table(job)}\n[dataset]\n"
                                                f"[conditioning.symmetrise]\n{k} = {v}\n",
        "conditioning.smooth": lambda k, v: f"[job]\n{_toml_table(job)}\n[dataset]\n"
                                            f"[conditioning.smooth]\n{_toml_table({'n_components': '1'}, k, v)}\n",
    }
    path = {"job": "job.{k}", "dataset": "dataset.{k}", "substructures.NAME": "substructures.A.{k}",
            "connections[i]": "connections[0].{k}", "conditioning.symmetrise": "conditioning.symmetrise.{k}",
            "conditioning.smooth": "conditioning.smooth.{k}"}
    cases = []
    for table, spec in SCHEMA.items():
        if table not in where:
            continue
        for key in spec.keys:
            # k and loss_factor take a table by direction: Q is none
            table_value = "{ Q = 1 }" if key in ("k", "loss_factor") else "{ x = 1 }"
            for bad in ("1979-05-27T07:32:00Z", table_value):
                cases.append((table, key, bad, path[table].format(k=key)))
            cases.append((table, key + "x", "1", "unknown key '" + path[table].format(k=key + "x")))
    return where, cases


_WHERE, _CASES = _schema_cases()


@pytest.mark.parametrize("table, key, value, named", _CASES, ids=[f"{c[0]}.{c[1]}={c[2][:6]}" for c in _CASES])
def test_every_job_key_with_a_wrong_value_or_name_exits_2_naming_it(tmp_path, capsys, table, key, value, named):
    text = _WHERE[table](key, value)
    p = tmp_path / "job.toml"
    p.write_text(text)
    code = main(["couple", str(p), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err, (text, err)


# ---------------------------------------------------------------------------
# issue 31 B8: data larger than memory is refused before it is touched
# ---------------------------------------------------------------------------

_TOO_LARGE = textwrap.dedent("""
    import resource, time
    import numpy as np
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))   # a 3 GiB machine: the old path dies here
    from fbsfast import FRF, Operating
    f = np.arange(1, 9) * 10.0
    o, b = [f"o{i}:+Z" for i in range(6)], [f"b{i}:+Z" for i in range(3)]
    zero_c, zero_r = np.zeros(1, complex), np.zeros(1)
    calls = {
        # the issue's reproducer: 10**12 cases of a broadcast zero (16 bytes until touched)
        "operating": (lambda: Operating(f, np.broadcast_to(zero_c, (8, 6, 10**12)), o),
                      "data of shape (8, 6, 1000000000000) (complex128) is 768,000,000,000,000 bytes"),
        "operating real": (lambda: Operating(f, np.broadcast_to(zero_r, (8, 6, 10**12)), o),
                           "data of shape (8, 6, 1000000000000) (complex128) is 768,000,000,000,000 bytes"),
        "frf": (lambda: FRF(np.arange(1.0, 10001.0), np.broadcast_to(zero_c, (10**4, 3000, 3000)),
                            [f"o{i}:+Z" for i in range(3000)], [f"b{i}:+Z" for i in range(3000)]),
                "data of shape (10000, 3000, 3000) (complex128) is 1,440,000,000,000 bytes"),
        # a broadcast whose shape does not fit the labels: refused by its shape, before a conversion copies it
        "frf shape": (lambda: FRF(f, np.broadcast_to(zero_r, (8, 6, 10**11)), o, b), "matches neither"),
        "operating shape": (lambda: Operating(f, np.broadcast_to(zero_r, (8, 7, 10**12)), o),
                            "6 channel labels for 7 channels"),
        "operating cases": (lambda: Operating(f, np.broadcast_to(zero_r, (8, 6, 10**12)), o, ["a", "b"]),
                            "2 case names for 1000000000000 cases"),
    }
    for name, (call, msg) in calls.items():
        t0 = time.perf_counter()
        try:
            call()
        except ValueError as e:
            assert msg in str(e) and ("more than the memory available" in str(e)) == ("bytes" in msg), (name, e)
        else:
            raise SystemExit(f"{name}: no ValueError")
        assert time.perf_counter() - t0 < 10.0, (name, time.perf_counter() - t0)   # (a loaded machine)
    print("ok")
""")


def _same_fbsfast() -> dict[str, str]:
    """The environment of a child that imports the fbsfast this process imports
    (the installed one in CI, the source tree with ``PYTHONPATH=python``)."""
    return {**os.environ, "PYTHONPATH": str(Path(fbsfast.__file__).resolve().parents[1])}


def test_data_larger_than_memory_is_refused_before_it_is_touched():
    """Issue 31 B8: ``Operating`` of a broadcast ``(8, 6, 10**12)`` grew
    past 4 GB (default case names, the finite check) and died of a
    MemoryError after 18-26 s; now a ValueError naming the argument, its
    shape and its bytes at once -- and a broadcast of the wrong shape is
    refused by its shape, not by the copy a conversion would make."""
    res = subprocess.run([sys.executable, "-c", _TOO_LARGE], capture_output=True, text=True, cwd="/", timeout=120,
                         env=_same_fbsfast())
    assert res.returncode == 0 and "ok" in res.stdout, res.stdout + res.stderr[-3000:]


def test_the_memory_check_weighs_the_converted_result(monkeypatch):
    """The bytes weighed are the complex128 result's, from the shape and
    dtype alone (a float32 input of 38 MB becomes 154 MB); below the
    available memory nothing is refused."""
    from fbsfast.data import _arrays

    f = np.arange(1.0, 9.0)
    o, b = [f"o{i}:+Z" for i in range(1000)], [f"b{i}:+Z" for i in range(1200)]
    x = np.zeros((8, 1000, 1200), np.float32)
    msg = r"data of shape \(8, 1000, 1200\) \(complex128\) is 153,600,000 bytes \(146 MiB\), more than the memory"
    monkeypatch.setattr(_arrays, "available_memory", lambda: 150 * 10**6)
    with pytest.raises(ValueError, match=msg):
        fbsfast.FRF(f, x, o, b)
    with pytest.raises(ValueError, match=msg):
        fbsfast.Operating(f, x, o)
    monkeypatch.setattr(_arrays, "available_memory", lambda: 160 * 10**6)
    assert fbsfast.FRF(f, x, o, b).data.dtype == np.complex128
    assert fbsfast.Operating(f, x, o).data.shape == (8, 1000, 1200)


def test_the_available_memory_is_read_from_the_machine_and_the_address_space_limit():
    from fbsfast.data import _arrays

    avail = _arrays.available_memory()
    meminfo = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
    assert avail is not None and 0 < avail <= int(meminfo["MemTotal"].split()[0]) * 1024
    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30)); "
            "from fbsfast.data import _arrays; print(_arrays.available_memory())")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=60,
                         env=_same_fbsfast())
    assert res.returncode == 0, res.stderr[-2000:]
    assert 0 <= int(res.stdout) < 2 << 30                                # the limit less what is mapped already


def test_line_weights_refuse_by_shape_and_size_before_any_copy():
    """``LineWeights`` checks the shape of ``values`` before it copies them, and
    the size of what it would copy against the memory (issue 31 B8): a
    broadcast view of the wrong shape, or of 10¹² channels' worth, is refused
    at once instead of being converted."""
    from fbsfast.data import weighting

    f = np.arange(1, 9) * 10.0
    with pytest.raises(ValueError, match=r"values must be \(n_lines, n_channels\) = \(8, 2\), got \(8, 3\)"):
        weighting.LineWeights(f, ["a:+Z", "b:+Z"], np.broadcast_to(np.ones(1), (8, 3)))
    with pytest.raises(ValueError, match=r"values of shape \(8, 1000000000000\) \(float64\) .* more than the memory"):
        weighting._real(np.broadcast_to(np.ones(1), (8, 10**12)), "values")

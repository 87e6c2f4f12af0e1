"""The typed boundary and the layout: one SolveOptions for every entry point,
a CouplingProblem built once per assembly layout, no reach into another
module's private names, the renamed modules still importable (with a
warning), and the one array conversion of the core."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

import fbsfast
import fbsfast.app.jobs
from fbsfast import _core
from fbsfast.datasets import road_noise

ROOT = Path(__file__).resolve().parents[1]
OUTS = ["B/mic:reri:S", "A/FRLI1:+X"]
INS = ["A/ti_l:INP:+Z"]


@pytest.fixture(scope="module")
def ds():
    return road_noise("S")


# ---------------------------------------------------------------------------
# one SolveOptions, one message
# ---------------------------------------------------------------------------

BAD_OPTIONS = [
    ({"rtol": -1}, "rtol must be finite and >= 0, got -1"),
    ({"atol": float("nan")}, "atol must be finite and >= 0, got nan"),
    ({"mode": "drop"}, "mode must be 'remove' or 'keep', got 'drop'"),
    ({"method": "qr"}, "method must be 'svd', 'lu' or 'auto', got 'qr'"),
    ({"cond_limit": 0.5}, "cond_limit must be >= 1, got 0.5"),
    ({"rank": -1}, "rank must be a non-negative integer, got -1"),
    ({"trunc": 1.5}, "trunc must be a non-negative integer, got 1.5"),
    ({"threads": 0}, "threads must be a positive integer, got 0"),
]


def _entry_points(ds):
    """Every public entry point that solves an interface problem, called with
    the solve options ``kw`` as keyword arguments."""
    asm = ds.assembly()
    rng = np.random.default_rng(0)
    a = rng.standard_normal((3, 4, 4)) + 1j * rng.standard_normal((3, 4, 4))
    Bu = fbsfast.signed_boolean([(1, 4)], 8)
    f = np.ones((ds.freq.size, 1))
    spring = next(c.name for c in asm.connections if isinstance(c.connector, fbsfast.Spring))
    return {
        "SolveOptions": lambda kw: fbsfast.SolveOptions(**kw),
        "pinv": lambda kw: fbsfast.pinv(a, **kw),
        "kernel": lambda kw: fbsfast.kernel(a, a, a, **kw),
        "lm_fbs": lambda kw: fbsfast.lm_fbs([a, a], Bu, **kw),
        "Assembly.couple": lambda kw: asm.couple(OUTS, INS, **kw),
        "Assembly.forces": lambda kw: asm.forces(INS, **kw),
        "Assembly.transmissibility": lambda kw: asm.transmissibility(INS, **kw),
        "Assembly.interface_forces": lambda kw: asm.interface_forces(INS, f, **kw),
        "Assembly.path_contributions": lambda kw: asm.path_contributions(OUTS[0], INS, f, **kw),
        "Assembly.response": lambda kw: asm.response(OUTS, INS, f, **kw),
        "Assembly.response_psd": lambda kw: asm.response_psd(OUTS, INS, f, **kw),
        "Assembly.couple_chunks": lambda kw: list(asm.couple_chunks(OUTS, INS, chunk_lines=64, **kw)),
        "Assembly.sweep": lambda kw: asm.sweep(OUTS, INS, [{f"stiffness.{spring}": 1e6}], **kw),
        "Assembly.sensitivity": lambda kw: asm.sensitivity(OUTS, INS, [f"stiffness.{spring}"], **kw),
        "identify": lambda kw: fbsfast.identify(asm, ds.exact.sel(["B/mic:reri:S"], INS),
                                                {f"stiffness.{spring}": 1e6}, multi_start=0, max_nfev=1, **kw),
        "InterfaceDiagnostics.effective_rank": lambda kw: asm.diagnostics().effective_rank(
            **{k: v for k, v in kw.items() if k not in ("threads", "method", "cond_limit")}),
    }


@pytest.mark.parametrize("kw, message", BAD_OPTIONS, ids=[next(iter(k)) for k, _ in BAD_OPTIONS])
def test_every_entry_point_rejects_a_bad_option_with_the_same_message(ds, kw, message):
    calls = _entry_points(ds)
    checked = 0
    key = next(iter(kw))
    for name, call in calls.items():
        if name == "InterfaceDiagnostics.effective_rank" and key in ("threads", "method", "cond_limit"):
            continue  # it takes the truncation only
        if name == "pinv" and key in ("method", "cond_limit"):
            continue  # the pseudo-inverse is always the SVD one (numpy's signature)
        with pytest.raises(ValueError) as e:
            call(kw)
        assert str(e.value) == message, f"{name}: {e.value}"
        assert isinstance(e.value, fbsfast.OptionError) and e.value.option == next(iter(kw)), name
        checked += 1
    assert checked >= 14, checked


# threads in a job file is the job's own key (job.threads, checked with the other job keys)
JOB_OPTIONS = [(k, m) for k, m in BAD_OPTIONS if "threads" not in k]


@pytest.mark.parametrize("kw, message", JOB_OPTIONS, ids=[next(iter(k)) for k, _ in JOB_OPTIONS])
def test_a_job_file_rejects_the_same_option_with_the_same_message(tmp_path, kw, message):
    (key, value), = kw.items()
    toml = f'[job]\noutputs = ["B/mic:reri:S"]\ninputs = ["A/ti_l:INP:+Z"]\n{key} = {_toml(value)}\n[dataset]\n'
    job = tmp_path / "job.toml"
    job.write_text(toml)
    with pytest.raises(fbsfast.app.jobs.JobError) as e:
        fbsfast.app.jobs.load_job(job)
    assert f"key 'job.{key}'" in str(e.value) and message in str(e.value)


def _toml(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float) and np.isnan(v):
        return "nan"
    return repr(v)


def test_options_object_and_keywords_give_the_same_coupling(ds):
    asm = ds.assembly()
    opts = fbsfast.SolveOptions(rtol=1e-8, threads=1)
    a = asm.couple(OUTS, INS, options=opts).data
    b = asm.couple(OUTS, INS, rtol=1e-8, threads=1).data
    assert np.array_equal(a, b)
    # keywords given replace the object's fields
    c = asm.couple(OUTS, INS, options=opts, method="auto").data
    assert np.allclose(c, a, rtol=1e-8, atol=0)
    assert fbsfast.SolveOptions(rcond=1e-3).rtol == 1e-3
    assert fbsfast.SolveOptions().effective_rtol == 1e-15
    assert fbsfast.SolveOptions(atol=1e-9).effective_rtol == 0.0
    assert fbsfast.SolveOptions(trunc=2, mode="keep").count == ("keep", 2)
    with pytest.raises(ValueError, match="method='lu' solves without truncation"):
        fbsfast.SolveOptions(method="lu", rank=3)


def test_kept_count_is_the_core_rule():
    sv = np.array([[10.0, 5.0, 1.0, 1e-13, 0.0], [1.0, 1.0, 1.0, 1.0, 1.0]])
    k = fbsfast.coupling.diagnosis.kept_count
    assert k(sv).tolist() == [4, 5]
    assert k(sv, rtol=0.2).tolist() == [2, 5]
    assert k(sv, trunc=1).tolist() == [4, 4]
    assert k(sv, fbsfast.SolveOptions(rank=3)).tolist() == [3, 3]


# ---------------------------------------------------------------------------
# the coupling problem is built once per layout
# ---------------------------------------------------------------------------

def test_a_cached_problem_serves_every_query_until_the_layout_changes(ds, monkeypatch):
    built = []
    real = _core.CouplingProblem

    def counting(*args, **kw):
        built.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(_core, "CouplingProblem", counting)
    asm = ds.assembly()
    assert not built
    Yc = asm.couple(OUTS, INS)
    f = np.ones((ds.freq.size, 1))
    asm.transmissibility(INS)
    asm.diagnostics()
    asm.path_contributions(OUTS[0], INS, f)
    asm.blocks(OUTS, INS)
    asm.couple(OUTS[:1], INS, method="lu")
    assert len(built) == 1
    # a new connection changes the layout: the next query builds again
    asm.connect("A", ["FRLI1:+Z"], None, connector=fbsfast.Spring(1e3), name="strut")
    asm.couple(OUTS, INS)
    asm.couple(OUTS, INS)
    assert len(built) == 2
    # replace() is a new assembly with its own problem; the original keeps its own
    other = asm.replace(connectors={"strut": fbsfast.Spring(2e3)})
    other.couple(OUTS, INS)
    assert len(built) == 3
    asm.couple(OUTS, INS)
    assert len(built) == 3
    # and the cached problem gives what a fresh one gives
    fresh = ds.assembly()
    assert np.array_equal(fresh.couple(OUTS, INS).data, Yc.data)
    assert asm.problem() is asm.problem()


def test_a_negated_substructure_is_not_copied():
    """Decoupling enters −Y as a sign of the block: the problem holds the
    FRF's own array (no negated copy), and removing B from the assembled
    chains gives back A (eq. 4.1 with a negated admittance)."""
    tc = fbsfast.models.two_chains(n_lines=64, joint_stiffness=3e4 * (1 + 0.02j))
    na, nb = tc.Y_A.shape[1], tc.Y_B.shape[1]
    la = [f"{i + 1}:+X" for i in range(na)]
    lb = [f"{i + 101}:+X" for i in range(nb)]
    AB = fbsfast.FRF(tc.freq, tc.exact, la + lb, la + lb)
    B = fbsfast.FRF(tc.freq, tc.Y_B, lb, lb)
    # B's DoFs joined to the assembly's (the extended interface); the joint
    # spring is left dangling on A with a free end, which carries no force
    asm = fbsfast.Assembly().add("AB", AB).add("B", B, negate=True).connect("AB", lb, "B", lb)
    n0 = sys.getrefcount(B.data)
    asm.problem()
    n1 = sys.getrefcount(B.data)
    assert n1 == n0 + 1                                       # held by the problem, not copied
    assert asm.is_negated("B") and asm.substructure("B") is B
    Ya = asm.couple([f"AB/{x}" for x in la], [f"AB/{x}" for x in la], rtol=1e-12).data
    assert np.max(np.abs(Ya - tc.Y_A)) < 1e-8 * np.max(np.abs(tc.Y_A))


# ---------------------------------------------------------------------------
# no reach into another module's private names
# ---------------------------------------------------------------------------

PRIVATE_MODULES = {"_core", "_arrays", "_deprecation", "_atomic", "_common"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            own.add(node.target.id)
        elif isinstance(node, ast.arg):
            own.add(node.arg)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                n = alias.name
                if n.startswith("_") and not n.startswith("__") and n not in PRIVATE_MODULES:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: from {node.module or '.'} import {n}")
        elif isinstance(node, ast.Attribute):
            n = node.attr
            if not n.startswith("_") or n.startswith("__") or n in own or n in PRIVATE_MODULES:
                continue
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: .{n}")
    return bad


def test_no_module_reaches_into_another_modules_private_names():
    files = sorted((ROOT / "python").rglob("*.py")) + sorted((ROOT / "benches").rglob("*.py"))
    assert len(files) > 40
    bad = [v for f in files for v in _violations(f)]
    assert not bad, "private names used across modules:\n" + "\n".join(bad)


def test_the_private_access_check_can_fail(tmp_path):
    probe = ROOT / "benches" / "_probe_private_access.py"
    probe.write_text("import fbsfast\nasm = fbsfast.Assembly()\nx = asm._subs\nfrom fbsfast.data.frf import _as_index\n")
    try:
        v = _violations(probe)
    finally:
        probe.unlink()
    assert len(v) == 2 and any("._subs" in x for x in v) and any("_as_index" in x for x in v)


# ---------------------------------------------------------------------------
# renamed names keep working for one release
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("old, new, name", [
    ("fbsfast.examples", "fbsfast.models", "chain"),
    ("fbsfast.reciprocal", "fbsfast.coupling.identities", "displacement_transmissibility"),
    ("fbsfast.diagnostics", "fbsfast.coupling.diagnosis", "InterfaceDiagnostics"),
])
def test_renamed_modules_import_with_a_deprecation_warning(old, new, name):
    code = textwrap.dedent(f"""
        import warnings, importlib
        warnings.simplefilter("error")
        new = importlib.import_module({new!r})
        try:
            from {old} import {name}
        except DeprecationWarning as w:
            assert {new!r} in str(w), w
        else:
            raise SystemExit("no warning")
        warnings.simplefilter("ignore")
        from {old} import {name} as obj
        assert obj is getattr(new, {name!r})
        import fbsfast
        assert callable(fbsfast.diagnostics)   # the function, not the module
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert res.returncode == 0, res.stderr + res.stdout


def test_renamed_attributes_warn():
    with pytest.warns(DeprecationWarning, match="ReciprocityCheck"):
        cls = fbsfast.Reciprocity
    assert cls is fbsfast.ReciprocityCheck
    with pytest.warns(DeprecationWarning, match="fbsfast.coupling.conditioning.ReciprocityCheck"):
        assert fbsfast.coupling.conditioning.Reciprocity is fbsfast.ReciprocityCheck
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the documented short names: no warning
        s = importlib.import_module("fbsfast.sensitivity")
        assert s is fbsfast.coupling.sensitivity
        assert importlib.import_module("fbsfast.identification") is fbsfast.coupling.identification


# ---------------------------------------------------------------------------
# the one conversion: strides and alignment checked in Rust
# ---------------------------------------------------------------------------

def test_a_structured_array_field_is_read_right_or_refused(ds):
    """Γ as a field of a structured array has byte strides (72, 24), not
    multiples of 16: the public API copies it, a direct core call refuses it
    (it was read between the elements: a coupled FRF 3.57 off numpy)."""
    rng = np.random.default_rng(1)
    nf, n = 6, 3
    Ya = rng.standard_normal((nf, n, n)) + 1j * rng.standard_normal((nf, n, n))
    Yb = rng.standard_normal((nf, n, n)) + 1j * rng.standard_normal((nf, n, n))
    Bu = fbsfast.signed_boolean([(0, 3), (1, 4), (2, 5)], 6)
    rec = np.zeros((nf, 3), dtype=[("g", complex), ("pad", "f8")])   # itemsize 24
    rec["g"] = rng.standard_normal((nf, 3)) + 1j * rng.standard_normal((nf, 3))
    G = rec["g"]
    assert G.strides == (72, 24)
    got = fbsfast.lm_fbs([Ya, Yb], Bu, interface_flexibility=G)
    want = fbsfast.lm_fbs([Ya, Yb], Bu, interface_flexibility=np.ascontiguousarray(G))
    assert np.allclose(got, want, rtol=1e-13, atol=0)
    with pytest.raises(ValueError, match=r"byte strides \(72, 24\) are not multiples of the 16-byte element"):
        _core.CouplingProblem([Ya, Yb], ["A", "B"], Bu.astype(complex), flexibility=G)
    odd = np.zeros(nf * 3 * 3 * 16 + 1, np.uint8)[1:].view(complex).reshape(nf, 3, 3)
    odd[...] = Ya
    with pytest.raises(ValueError, match="not aligned"):
        _core.pinv(odd, fbsfast.SolveOptions())
    assert np.allclose(fbsfast.pinv(odd), np.linalg.pinv(Ya))


def test_too_large_a_workspace_is_a_memory_error_not_an_abort():
    code = textwrap.dedent("""
        import numpy as np, fbsfast
        big = np.broadcast_to(np.ones((1, 1, 1), complex), (1, 10**5, 10**5))
        for f in (lambda: fbsfast.svd(big, compute_uv=False), lambda: fbsfast.cmif(big),
                  lambda: fbsfast.kernel(big[:, :1], big, big[:, :, :1])):
            try:
                f()
            except MemoryError as e:
                assert "bytes" in str(e), e
            else:
                raise SystemExit("no MemoryError")
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=120)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]


def test_non_finite_inputs_are_non_finite_errors_in_every_kernel():
    """A NaN reaching the core is always a NonFiniteError (a ValueError) naming
    the argument and, where it has one, the line: also in the sweep and the
    direct solve, which reported it as a plain shape error before."""
    nf, m = 4, 2
    # two substructures joined at m DoF pairs (the sweep is the coupling problem's own)
    Ya = np.broadcast_to(np.eye(m + 1, dtype=complex) * 1.5, (nf, m + 1, m + 1)).copy()
    Bu = fbsfast.signed_boolean([(1 + i, m + 1 + i) for i in range(m)], 2 * m + 1)
    problem = _core.CouplingProblem([Ya, Ya[:, :m, :m].copy()], ["A", "B"], Bu.astype(complex))
    G = np.zeros((2, nf, m), complex)
    G[1, 2, 0] = np.nan
    with pytest.raises(_core.NonFiniteError, match="variant 1 is not finite at line 2") as e:
        problem.sweep([0], [0], G, None, False, fbsfast.SolveOptions())
    assert (e.value.arg, e.value.line, e.value.row) == ("interface_flexibility", 2, None)
    n = 3
    ident = (np.arange(n + 1, dtype=np.int64), np.arange(n, dtype=np.int64), np.ones(n, complex))
    loads = np.ones((n, 1), complex)
    loads[1, 0] = np.inf
    with pytest.raises(_core.NonFiniteError, match="loads is not finite at row 1, column 0"):
        _core.mck_receptance(n, ident, ident, None, np.array([1.0, 2.0]), [0], [0], 1, None, loads)
    with pytest.raises(_core.NonFiniteError, match="freq is not finite at line 1") as e:
        _core.mck_receptance(n, ident, ident, None, np.array([1.0, np.nan]), [0], [0], 1)
    assert e.value.line == 1

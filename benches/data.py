"""The data of the benchmark cases: random symmetric receptances, block
diagonals, the case-3 coupling problem, the road-noise problem as a numpy
user builds it."""

from __future__ import annotations

from typing import Any

import numpy as np

import fbsfast
from harness import SIZES


def random_complex(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def random_symmetric(rng: np.random.Generator, nf: int, n: int, chunk: int = 128) -> np.ndarray:
    """(nf, n, n) complex symmetric (Y = Yᵀ, like a reciprocal receptance), in chunks of lines."""
    out = np.empty((nf, n, n), dtype=np.complex128)
    for s in range(0, nf, chunk):
        e = min(nf, s + chunk)
        r = random_complex(rng, (e - s, n, n))
        np.add(r, r.transpose(0, 2, 1), out=out[s:e])
        out[s:e] *= 0.5
    return out


def blockdiag(blocks: list[np.ndarray]) -> np.ndarray:
    """The (nf, n, n) block-diagonal admittance pyFBS works on."""
    nf = blocks[0].shape[0]
    n = sum(b.shape[1] for b in blocks)
    Y = np.zeros((nf, n, n), dtype=np.complex128)
    o = 0
    for b in blocks:
        k = b.shape[1]
        Y[:, o:o + k, o:o + k] = b
        o += k
    return Y


def mem_available_bytes() -> int:
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return 0


def case3_data(nf: int) -> dict[str, Any]:
    """Case 3 substructures: A = 6 inputs + 60 interface, B = 60 interface + 201 outputs."""
    s = SIZES
    n_in, m, n_out = s["c3_in"], s["c3_m"], s["c3_out"]
    nA, nB = n_in + m, m + n_out
    rng = np.random.default_rng(0)
    Y_A = random_symmetric(rng, nf, nA)
    Y_B = random_symmetric(rng, nf, nB)
    ca = np.arange(n_in, nA)              # A's interface (A-local)
    cb = np.arange(m)                     # B's interface (B-local)
    ia = np.arange(n_in)                  # A's inputs (A-local)
    ob = np.arange(m, nB)                 # B's outputs (B-local)
    Bu = fbsfast.signed_boolean([(int(i), nA + int(j)) for i, j in zip(ca, cb)], nA + nB)
    return dict(Y_A=Y_A, Y_B=Y_B, nA=nA, nB=nB, m=m, ca=ca, cb=cb, ia=ia, ob=ob, Bu=Bu,
                rows=nA + ob, cols=ia)


def roadnoise_problem(ds: Any) -> dict[str, Any]:
    """What a numpy user builds from the road-noise FRFs: the signed Booleans
    Bu (on outputs) and Bf (on inputs) of the block-diagonal Y, the A- and
    B-local indices of every interface pair, and the connectors' flexibility
    Γ (nf, m) (1/k of every spring, 1/K(ω) of every mount)."""
    A, B = ds.A, ds.B
    pairs = [(a, b) for (_, ad, _, bdofs, _, _) in ds.connections for a, b in zip(ad, bdofs)]
    G = np.concatenate([conn.flexibility(ds.freq, ad) for (_, ad, _, _, conn, _) in ds.connections], axis=1)
    m = len(pairs)
    ao = np.array([A.outputs.index(a) for a, _ in pairs])
    ai = np.array([A.inputs.index(a) for a, _ in pairs])
    bo = np.array([B.outputs.index(b) for _, b in pairs])
    bi = np.array([B.inputs.index(b) for _, b in pairs])
    nAo, nAi = len(A.outputs), len(A.inputs)
    Bu = np.zeros((m, nAo + len(B.outputs)))
    Bf = np.zeros((m, nAi + len(B.inputs)))
    k = np.arange(m)
    Bu[k, ao], Bu[k, nAo + bo] = 1.0, -1.0
    Bf[k, ai], Bf[k, nAi + bi] = 1.0, -1.0
    inputs = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    return dict(A=A, B=B, nf=ds.freq.size, m=m, G=G, ao=ao, ai=ai, bo=bo, bi=bi, Bu=Bu, Bf=Bf,
                cols=np.array([A.inputs.index(i.split("/", 1)[1]) for i in inputs]), inputs=inputs,
                outputs=[f"A/{o}" for o in A.outputs] + [f"B/{o}" for o in B.outputs])


def machine_mem_gb() -> float:
    with open("/proc/meminfo") as f:
        return int(f.readline().split()[1]) / 1024 / 1024


def ds_bytes(*frfs: Any) -> float:
    return sum(f.data.nbytes for f in frfs) / 1e9


def interface_matrix(Y_A: np.ndarray, Y_B: np.ndarray, ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Cc = Bu Y Buᵀ = Y_A[ca, ca] + Y_B[cb, cb] for the signed Boolean of A-minus-B pairs."""
    return Y_A[:, ca[:, None], ca] + Y_B[:, cb[:, None], cb]



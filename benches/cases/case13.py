"""Case 13: the cached coupling problem. ``Assembly.couple`` of the road-noise M
vehicle called 20 times in a row on one assembly (the core's coupling
problem is built once and reused) against the same 20 calls on a fresh
assembly each time (the problem built for every call, as fbsfast 0.1 did)."""

from __future__ import annotations

from harness import Bench, CaseResult, Contender, ErrorCheck, Work, attach_roofline, attach_threads, interleave

CALLS = 20


def run(bench: Bench) -> CaseResult:
    from fbsfast.datasets import road_noise

    size = "S" if bench.quick else "M"
    ds = road_noise(size, seed=0, threads=bench.threads)
    outs = ["B/mic:reri:S", "A/FRLI1:+X"]
    ins = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    th = bench.threads
    asm = ds.assembly()

    def cached(threads=th):
        out = None
        for _ in range(CALLS):
            out = asm.couple(outs, ins, threads=threads).data
        return out

    def rebuilt():
        out = None
        for _ in range(CALLS):
            out = ds.assembly().couple(outs, ins, threads=th).data
        return out

    cs = [
        Contender(f"{CALLS} x couple, a fresh assembly each", rebuilt, "fbsfast",
                  "the coupling problem (maps, Bu, Gamma of the connectors) built for every call"),
        Contender(f"{CALLS} x couple, one assembly", cached, "fbsfast", "the problem built once, then reused"),
        Contender(f"{CALLS} x couple, one assembly, threads=1", lambda: cached(1), "fbsfast", "one core"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("13", cs, bench.repeat, check)
    nf = ds.freq.size
    res = CaseResult("13", f"the cached coupling problem: {CALLS} couplings of road-noise {size} ({nf} lines, "
                     f"{len(outs)} outputs x {len(ins)} inputs, {ds.interface_dofs} interface DoFs)", nf * CALLS,
                     {"size": size, "nf": nf, "calls": CALLS}, nf * len(outs) * len(ins) * 16, cs, cs[0].name,
                     cs[1].name)
    m, p, q = ds.interface_dofs, len(outs), len(ins)
    attach_roofline(res, bench, Work(CALLS * nf * 16 * (p * m + 2 * m * m + m * q + p * q + m),
                                     CALLS * nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "per call: read x, Cc's blocks, y and Gamma, write Y_C; LU, solve, product"))
    attach_threads(res, cs[1].name, cs[2].name, bench)
    per = {c.name: c.measured.best / CALLS * 1e3 for c in cs}
    res.notes.append(f"per call: {per[cs[0].name]:.1f} ms rebuilt, {per[cs[1].name]:.1f} ms cached; "
                     f"lines/s counts every call's lines.")
    return res

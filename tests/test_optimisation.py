"""Chapter 5: connection stiffnesses perturbed ×3 are recovered by the
global (differential evolution) + local search on the target function of
eq. 5.7, with the mode pair table re-computed at every design."""

import numpy as np
import pytest

from fbsfast import MCKModel
from fbsfast.models.cms import Component, Link, ModalCoupling
from fbsfast.correlation import target_function
from fbsfast.datasets import road_noise
from fbsfast.models import lattice
from fbsfast.coupling.optimisation import optimise_connections
from fbsfast import sensitivity as S

TRUE = {"stiffness.J1": 2.0e5, "stiffness.J2": 6.0e4, "stiffness.J3": 1.5e5}


def system(values):
    Ma, Ca, Ka = lattice(3, 4, seed=1)
    Mb, Cb, Kb = lattice(3, 3, seed=2)
    A = Component("A", MCKModel(Ma, Ka, C=Ca), ["10:+X", "11:+X", "12:+X"])
    B = Component("B", MCKModel(Mb, Kb, C=Cb), ["1:+X", "2:+X", "3:+X"])
    links = [Link.spring(f"J{j + 1}", f"A/{a}:+X", f"B/{b}:+X", stiffness=values[f"stiffness.J{j + 1}"], damper=2.0)
             for j, (a, b) in enumerate(((10, 1), (11, 2), (12, 3)))]
    return ModalCoupling([A, B], links)


def test_stiffnesses_perturbed_by_three_are_recovered():
    truth = system(TRUE)
    # the "test": the true system's modes at 8 measured DoFs and two FRFs
    dofs = ["A/1:+X", "A/4:+X", "A/7:+X", "A/9:+X", "B/5:+X", "B/6:+X", "B/8:+X", "B/9:+X"]
    mm = truth.modal_model(dofs)
    el = mm.freq_hz > 0
    f_ref, phi_ref = mm.freq_hz[el][:8], mm.shapes[:, el][:, :8]
    freq = np.linspace(5.0, 120.0, 80)
    H_ref = truth.modal_model(["A/1:+X", "B/9:+X", "A/4:+X"]).frf(freq, ["A/1:+X", "B/9:+X"], ["A/4:+X"])
    start = {k: v * f for (k, v), f in zip(TRUE.items(), (3.0, 1 / 3.0, 3.0))}
    model = system(start)
    names = list(TRUE)
    bounds = {n: (TRUE[n] / 30, TRUE[n] * 30) for n in names}
    res = optimise_connections(model, names, bounds, reference_freq=f_ref, reference_shapes=phi_ref,
                               shape_dofs=dofs, reference_frf=H_ref, popsize=12, maxiter=40, seed=1)
    for n in names:
        assert abs(res.values[n] / TRUE[n] - 1) < 1e-3, (n, res.values[n], TRUE[n])
    # the target falls by the stated factor: at least 1e4 (it is ~0 at the truth, rounding only)
    assert float(res.target_final) < 1e-4 * float(res.target_start)
    assert res.history and res.history[-1] <= res.history[0]
    assert res.n_evaluations > 100
    # mode pair tables before and after: every reference mode paired with MAC ~1 after
    after = res.pairs_after
    assert after is not None and np.all(after.mac[after.primary] > 0.999)
    assert res.pairs_before is not None
    # the start value of the target is the correlation module's own target function
    mm0 = model.modal_model(dofs)
    el0 = mm0.freq_hz > 0
    H0 = model.modal_model(["A/1:+X", "B/9:+X", "A/4:+X"]).frf(freq, ["A/1:+X", "B/9:+X"], ["A/4:+X"])
    tf = target_function(f_ref, phi_ref, mm0.freq_hz[el0][:16], mm0.shapes[:, el0][:, :16], H_ref=H_ref.data,
                         H_model=H0.data, freq=freq, modulus="db")
    assert float(tf) == pytest.approx(float(res.target_start), rel=1e-9)
    assert "stiffness.J1" in str(res)


def test_frf_only_optimisation_of_an_fbs_assembly_through_sweep():
    """An FBS Assembly: a generation is one sweep (one Rust call)."""
    ds = road_noise("S")
    asm0 = ds.assembly()
    truth = S.apply(asm0, {"stiffness.GUIL": 1e5})
    outs, ins = ds.compared_outputs, ds.compared_inputs
    ref = truth.couple(outs, ins)
    model = S.apply(asm0, {"stiffness.GUIL": 3e5})
    res = optimise_connections(model, ["stiffness.GUIL"], {"stiffness.GUIL": (1e3, 1e7)}, reference_frf=ref,
                               popsize=8, maxiter=15, seed=0)
    assert abs(res.values["stiffness.GUIL"] / 1e5 - 1) < 1e-3
    assert float(res.target_final) < 1e-3 * float(res.target_start)


def test_bad_input():
    model = system(TRUE)
    with pytest.raises(ValueError, match="bounds are needed for every parameter"):
        optimise_connections(model, ["stiffness.J1"], {}, reference_frf=None)
    with pytest.raises(ValueError, match="give reference modes, a reference FRF, or both"):
        optimise_connections(model, ["stiffness.J1"], {"stiffness.J1": (1.0, 1e9)})
    with pytest.raises(ValueError, match="0 < low < high"):
        optimise_connections(model, ["stiffness.J1"], {"stiffness.J1": (0.0, 1e9)}, reference_freq=[1.0],
                             reference_shapes=np.ones((1, 1)), shape_dofs=["A/1:+X"])
    with pytest.raises(ValueError, match="outside its bounds"):
        optimise_connections(model, ["stiffness.J1"], {"stiffness.J1": (1.0, 10.0)}, reference_freq=[1.0],
                             reference_shapes=np.ones((1, 1)), shape_dofs=["A/1:+X"])

"""The road input of :func:`fbsfast.models.road.road_response`: the large mass
that imposes the road's acceleration is the model's (issue 31 E6)."""

import numpy as np
import pytest

from fbsfast.models import vehicle
from fbsfast.models.cms import Component, Link, ModalCoupling
from fbsfast.models.road import contact_mass, iso8608, road_response, track_inputs


@pytest.fixture(scope="module")
def car():
    v = vehicle()
    comps = [Component(name, v.components[name], v.interfaces[name],
                       fictitious_mass=({"Z": 40.0} if name == "body" else {"Z": 300.0}), f_max=150.0)
             for name in ("body", "front", "rear")]
    links = [Link.spring(n, a, b, stiffness=k, damper=c, mass=m) for n, a, b, k, c, m in v.links]
    return v, ModalCoupling(comps, links)


def test_the_input_mass_is_the_models(car):
    """``road_response`` without ``input_mass`` used 1 kg while the vehicle holds 1e9 kg on its contact
    DoFs: every PSD 1e18 too small, with no word. It reads the mass from the model now; a different
    one is refused, naming the DoF."""
    v, mc = car
    f = np.linspace(0.5, 50.0, 120)
    S = track_inputs(iso8608(f, "C", 60 / 3.6, quantity="acceleration"), 2, coherence=0.3)
    ins = [v.tracks["left"][0], v.tracks["right"][0], v.tracks["left"][1], v.tracks["right"][1]]
    masses = {lab: v.components[lab.split("/")[0]].M[i, i] for lab in ins
              for i in [v.components[lab.split("/")[0]].dofs.index(lab.split("/")[1])]}
    assert set(masses.values()) == {v.input_mass}
    assert contact_mass(mc, ins) == v.input_mass
    res = road_response(mc, f, v.outputs, v.tracks, S, delay=0.1)
    ref = road_response(mc, f, v.outputs, v.tracks, S, delay=0.1, input_mass=v.input_mass)
    assert np.array_equal(res.psd, ref.psd) and np.array_equal(res.rms, ref.rms)
    # the response per unit road acceleration: the seat moves with the road at the lowest line
    H = mc.frf(f, v.outputs, ins, quantity="accelerance").data * v.input_mass
    assert 0.5 < abs(H[0, 0, :].sum()) < 2.0
    with pytest.raises(ValueError, match=r"input_mass=1 kg is not the mass on the contact DoF "
                                         r"'front/patch_l:\+Z' in the model \(1e\+09 kg\)"):
        road_response(mc, f, v.outputs, v.tracks, S, input_mass=1.0)
    for bad in (0.0, -1.0, np.nan, "heavy", [1e9]):
        with pytest.raises(ValueError, match="input_mass must be a mass > 0 kg"):
            road_response(mc, f, v.outputs, v.tracks, S, input_mass=bad)


def test_unequal_contact_masses_and_a_system_without_masses_are_refused(car):
    v, mc = car
    f = np.linspace(0.5, 50.0, 40)
    S = iso8608(f, "C", 20.0, quantity="acceleration")
    tracks = {"left": ("front/patch_l:+Z", "rear/patch_l:+Z"), "right": ("front/patch_r:+Z", "front/hub_r:+Z")}
    with pytest.raises(ValueError, match=r"not the mass on the contact DoF 'front/hub_r:\+Z'.*\(40 kg\)"):
        road_response(mc, f, v.outputs, tracks, S)

    class Plain:  # only sensitivity(): no masses to read
        def sensitivity(self, f, outputs, inputs, parameters, quantity, threads=None):
            return mc.frf(f, outputs, inputs, quantity=quantity), {}

        def value(self, name):
            return 0.0

    with pytest.raises(ValueError, match=r"input_mass: Plain does not expose the masses"):
        road_response(Plain(), f, v.outputs, v.tracks, S)
    got = road_response(Plain(), f, v.outputs, v.tracks, S, input_mass=v.input_mass)
    assert np.allclose(got.psd, road_response(mc, f, v.outputs, v.tracks, S).psd, rtol=1e-12)

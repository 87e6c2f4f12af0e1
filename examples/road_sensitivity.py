"""
Road input: modal coupling and RMS sensitivities
=================================================

The study of the vehicle-sensitivity paper (*Sensitivity of Vehicle System
Vibrations to Subsystem Structural Variations*; see the references page of
the documentation) on fbsfast's vehicle model:

1. the body, front and rear axle computed as components with fictitious
   masses at their interfaces (modes up to 100 Hz, as the paper's Table 3);
2. coupled through the suspension links (eqs. 5–10); the coupled natural
   frequencies against the directly assembled model (Table 4);
3. a class-C random road (ISO 8608) at 60 km/h, the rear wheels delayed by
   wheelbase / speed (eq. 22); the acceleration PSD and RMS at the seat and
   on the floor (eqs. 23–24, Tables 5–6), against the assembled model;
4. the RMS sensitivities to every link stiffness, damper and mass and to the
   lowest body frequencies (eqs. 17–21, 25–26) — checked against central
   differences as the paper's Tables 7–9 do — and their ranking.

Run: ``python examples/road_sensitivity.py [--speed 60] [--road C]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fbsfast.models import vehicle
from fbsfast.models.cms import Component, Link, ModalCoupling
from fbsfast.models.road import iso8608, road_response, track_inputs


def build(f_max: float = 100.0) -> tuple:
    v = vehicle()
    comps = [Component(name, v.components[name], v.interfaces[name],
                       fictitious_mass={"Z": 40.0} if name == "body" else {"Z": 300.0}, f_max=f_max)
             for name in ("body", "front", "rear")]
    links = [Link.spring(n, a, b, stiffness=k, damper=c, mass=m) for n, a, b, k, c, m in v.links]
    return v, ModalCoupling(comps, links)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speed", type=float, default=60.0, help="km/h")
    ap.add_argument("--road", default="C", help="ISO 8608 class A-H")
    args = ap.parse_args()

    t0 = time.perf_counter()
    v, mc = build()
    print(f"{mc}  (built in {time.perf_counter() - t0:.2f} s)")
    for c in mc.components.values():
        print(f"  {c}")

    # coupled frequencies against the assembled model (Table 4)
    import scipy.linalg as sla

    ref = mc.assembled()
    Kd, Md = ref.K.toarray(), ref.M.toarray()
    f_ref = np.sqrt(np.maximum(sla.eigh(Kd, Md, eigvals_only=True), 0)) / (2 * np.pi)
    f_cms = mc.modes().freq_hz
    el = np.flatnonzero(f_ref > 0.5)[:12]
    print("\ncoupled natural frequencies [Hz]:  modal coupling   direct     error %")
    for i in el:
        err = 100 * (f_cms[i] / f_ref[i] - 1)
        print(f"  mode {i + 1:3d}                     {f_cms[i]:10.4f} {f_ref[i]:10.4f}   {err:+.4f}")

    # the road
    freq = np.linspace(0.5, 50.0, 500)
    speed = args.speed / 3.6
    S = track_inputs(iso8608(freq, args.road, speed, quantity="acceleration"), 2, coherence=0.0)
    tau = v.wheelbase / speed
    params = mc.parameters()
    params = [p for p in params if not p.startswith("frequency.")] + \
             [f"frequency.body.{r}" for r in range(mc.components["body"].n_modes)
              if mc.components["body"].freq_hz[r] > 0][:4]
    t0 = time.perf_counter()
    res = road_response(mc, freq, v.outputs, v.tracks, S, delay=tau, input_mass=v.input_mass, parameters=params)
    t_sens = time.perf_counter() - t0

    class Direct:  # the assembled model through the same road formulas (no sensitivities)
        def sensitivity(self, f, outputs, inputs, parameters, quantity, threads=None):
            return ref.frf(f, outputs, inputs, quantity=quantity), {}

        def value(self, name):
            return 0.0

    direct = road_response(Direct(), freq, v.outputs, v.tracks, S, delay=tau, input_mass=v.input_mass)
    print(f"\nroad class {args.road} at {args.speed:g} km/h, rear delay {tau:.3f} s; acceleration RMS 0.5-50 Hz:")
    print(f"  {'output':<18} {'modal coupling':>15} {'direct':>10} {'error %':>9}")
    for j, o in enumerate(v.outputs):
        print(f"  {o:<18} {res.rms[j]:12.4f} m/s2 {direct.rms[j]:10.4f} {100 * (res.rms[j] / direct.rms[j] - 1):+9.4f}")

    print(f"\nRMS sensitivities at the seat ({len(params)} parameters, {t_sens:.2f} s with the responses):")
    # central differences for the top three, as Tables 7-9 compare
    ranking = res.ranking(v.seat)
    print(f"  {'parameter':<22} {'p dσ/dp / σ':>12} {'dσ/dp':>12} {'finite diff.':>13}")
    for name, rel in ranking:
        d = res.drms[name][0]
        x0 = res.values[name]
        line = f"  {name:<22} {rel:12.4f} {d:12.4e}"
        if name == ranking[0][0] or name == ranking[1][0] or name == ranking[2][0]:
            h = 1e-6 * x0
            up = road_response(mc.with_values({name: x0 + h}), freq, [v.seat], v.tracks, S, delay=tau,
                               input_mass=v.input_mass).rms[0]
            dn = road_response(mc.with_values({name: x0 - h}), freq, [v.seat], v.tracks, S, delay=tau,
                               input_mass=v.input_mass).rms[0]
            line += f" {(up - dn) / (2 * h):13.4e}"
        print(line)


if __name__ == "__main__":
    main()

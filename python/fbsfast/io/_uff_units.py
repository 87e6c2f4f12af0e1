"""The units a UFF dataset 58 declares, and the quantity they and its data types say.

A dataset 58 says its units two ways, and writers use either:

* records 8-11 (abscissa, ordinate numerator, ordinate denominator, z axis)
  each carry unit exponents (length, force, temperature) and a units label;
  the values are in the units of the file's unit system, the last dataset
  164 before it (none: SI). Dataset 164's factors convert to SI by
  division: ``SI = value / (length**e_L · force**e_F)`` (mm/mN files:
  length 1000, force 1000);
* the units label itself (``g``, ``mm/s``, ``g^2/Hz``, ``(1/N)*(m/s^2)``):
  Testlab, Simcenter and others write the values in the unit the label
  names, whatever dataset 164 says.

:func:`record_scale` takes both. A label that names a unit (:func:`parse`)
gives the factor to SI (exact: ``g`` = 9.80665 m/s², ``in`` = 0.0254 m,
``lbf`` = 4.4482216152605 N, ``psi`` = lbf/in², prefixes m, c, µ, k; a power
of a unit takes the power of its factor: g²/Hz → 9.80665²); a blank or
``NONE`` label leaves it to dataset 164 and the exponents; where both say
something and disagree, or a label names no unit fbsfast knows, the record
is refused naming the label — non-SI data never passes on as SI.
The ordinate is ordinate / denominator (an FRF's ``m/s^2`` over ``N``).

:func:`quantities` says what the response of a record is — displacement,
velocity, acceleration (of a translation or a rotation), force, pressure —
from record 9's specific data type and from the dimension of the units
labels, each where it says anything (types 0 unknown and 1 general, and a
blank label, say nothing); the readers of :mod:`fbsfast.io.uff` compare the
two.
"""

from __future__ import annotations

import functools
import logging
import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("fbsfast.io")

# dimensions: exponents of (length, mass, time, angle); the angle is kept
# apart so that a rotation's units (rad/s²) are told from a translation's
Dims = tuple[int, int, int, int]
_L: Dims = (1, 0, 0, 0)
_M: Dims = (0, 1, 0, 0)
_T: Dims = (0, 0, 1, 0)
_A: Dims = (0, 0, 0, 1)
_ONE: Dims = (0, 0, 0, 0)


def _add(a: Dims, b: Dims, k: int = 1) -> Dims:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2], a[3] + k * b[3])


_ACC: Dims = _add(_L, _T, -2)
_FORCE: Dims = _add(_M, _ACC)
_MOMENT: Dims = _add(_FORCE, _L)
_PRESSURE: Dims = _add(_FORCE, _L, -2)
_FREQ: Dims = _add(_ONE, _T, -1)

_G = 9.80665  # standard gravity, m/s² (exact by definition, CGPM 1901)
_IN = 0.0254  # m (exact, 1959)
_LBF = 4.4482216152605  # N: 1 lb (0.45359237 kg, exact) × g
_FT = 0.3048

#: unit symbol -> (factor to SI, dimensions); every factor exact by definition
UNITS: dict[str, tuple[float, Dims]] = {
    "m": (1.0, _L), "mm": (1e-3, _L), "cm": (1e-2, _L), "um": (1e-6, _L), "in": (_IN, _L), "ft": (_FT, _L),
    "mil": (_IN * 1e-3, _L),
    "g": (_G, _ACC), "G": (_G, _ACC),
    "N": (1.0, _FORCE), "mN": (1e-3, _FORCE), "kN": (1e3, _FORCE), "lbf": (_LBF, _FORCE), "kgf": (_G, _FORCE),
    "Nm": (1.0, _MOMENT),
    "Pa": (1.0, _PRESSURE), "kPa": (1e3, _PRESSURE), "MPa": (1e6, _PRESSURE), "hPa": (1e2, _PRESSURE),
    "mbar": (1e2, _PRESSURE), "bar": (1e5, _PRESSURE), "psi": (_LBF / _IN**2, _PRESSURE),
    "s": (1.0, _T), "sec": (1.0, _T), "ms": (1e-3, _T), "Hz": (1.0, _FREQ), "kHz": (1e3, _FREQ),
    "rad": (1.0, _A), "mrad": (1e-3, _A), "deg": (math.pi / 180, _A),
    "kg": (1.0, _M),
}
#: symbols also read in another case (old I-DEAS files write ``HZ``, ``LBF``…): none is ambiguous
_FOLDED = {k.lower(): k for k in ("Hz", "kHz", "Pa", "kPa", "lbf", "psi", "rad", "deg", "in", "sec", "Nm")}
#: labels that name no unit (the file's unit system and exponents decide)
UNDECLARED = {"", "none", "unknown", "-", "n/a"}


@dataclass(frozen=True)
class Unit:
    """A unit: SI value = value × ``factor``; ``dims`` its dimension."""

    factor: float
    dims: Dims

    def __mul__(self, other: Unit) -> Unit:
        return Unit(self.factor * other.factor, _add(self.dims, other.dims))

    def __truediv__(self, other: Unit) -> Unit:
        return Unit(self.factor / other.factor, _add(self.dims, other.dims, -1))

    def __pow__(self, n: int) -> Unit:
        try:
            f = self.factor ** n
        except OverflowError:
            raise ValueError("its factor to SI is out of range") from None
        return Unit(f, (self.dims[0] * n, self.dims[1] * n, self.dims[2] * n, self.dims[3] * n))


_NORMAL = (("²", "^2"), ("³", "^3"), ("⁴", "^4"), ("⁻¹", "^-1"), ("⁻²", "^-2"), ("⁻³", "^-3"), ("**", "^"),
           ("·", "*"), ("µ", "u"), ("μ", "u"), ("°", "deg"))
_TOKEN = re.compile(r"\s*(?:(?P<name>[A-Za-z]+)(?P<exp>-?\d+)?|(?P<num>\d+)|(?P<op>[*/^().\-]))")


class _Parser:
    """Recursive descent over ``expr := term ((* | / | . | -  | blank) term)*``,
    ``term := atom (^ int)?``, ``atom := unit[int] | 1 | ( expr )``."""

    def __init__(self, text: str) -> None:
        self.toks: list[tuple[str, str]] = []
        pos = 0
        s = text
        while pos < len(s):
            m = _TOKEN.match(s, pos)
            if m is None or m.end() == pos:
                if s[pos:].strip() == "":
                    break
                raise ValueError(f"unexpected {s[pos:].strip()[:1]!r}")
            if m.group("name"):
                self.toks.append(("name", m.group("name")))
                if m.group("exp"):
                    self.toks.append(("^", ""))
                    self.toks.append(("int", m.group("exp")))
            elif m.group("num"):
                self.toks.append(("int", m.group("num")))
            else:
                op = m.group("op")
                self.toks.append((op if op in "/^()" else "*", ""))
            pos = m.end()
        self.i = 0

    def peek(self) -> str | None:
        return self.toks[self.i][0] if self.i < len(self.toks) else None

    def take(self) -> tuple[str, str]:
        t = self.toks[self.i]
        self.i += 1
        return t

    def expr(self) -> Unit:
        u = self.term()
        while self.peek() in ("*", "/", "name", "int", "("):
            op = self.peek()
            if op in ("*", "/"):
                self.take()
            u = u / self.term() if op == "/" else u * self.term()
        return u

    def term(self) -> Unit:
        u = self.atom()
        if self.peek() == "^":
            self.take()
            sign = 1
            if self.peek() == "*":  # '^-2' tokenised as '^', '-', '2'
                self.take()
                sign = -1
            kind, val = self.take() if self.peek() == "int" else ("", "")
            if kind != "int":
                raise ValueError("an exponent must be an integer")
            n = sign * int(val)
            if abs(n) > 12:  # no unit label needs more; a huge one would overflow the factor
                raise ValueError(f"exponent {n} out of range")
            u = u ** n
        return u

    def atom(self) -> Unit:
        if self.peek() is None:
            raise ValueError("incomplete")
        kind, val = self.take()
        if kind == "(":
            u = self.expr()
            if self.peek() != ")":
                raise ValueError("unbalanced parentheses")
            self.take()
            return u
        if kind == "int":
            if val != "1":
                raise ValueError(f"a number {val} in a unit")
            return Unit(1.0, _ONE)
        if kind == "name":
            sym = val if val in UNITS else _FOLDED.get(val.lower())
            if sym is None:
                raise ValueError(f"unknown unit {val!r}")
            return Unit(*UNITS[sym])
        raise ValueError(f"unexpected {kind!r}")


def parse(label: Any) -> Unit | None:
    """The unit a units label names, or None for a label naming none
    (blank, ``NONE``); ``ValueError`` (the reason) for one fbsfast cannot read."""
    text = str(label if label is not None else "").strip()
    if len(text) > 80:  # a record's units label holds 20 characters
        raise ValueError(f"{len(text)} characters, too long for a units label")
    return _parse(text)


@functools.lru_cache(maxsize=512)  # a file repeats a few labels over thousands of records
def _parse(text: str) -> Unit | None:
    if text.lower() in UNDECLARED:
        return None
    for a, b in _NORMAL:
        text = text.replace(a, b)
    p = _Parser(text)
    u = p.expr()
    if p.peek() is not None:
        raise ValueError(f"unexpected {p.toks[p.i][0]!r}")
    if not (math.isfinite(u.factor) and u.factor > 0):
        raise ValueError("its factor to SI is out of range")
    return u


# ---------------------------------------------------------------------------
# the file's unit system (dataset 164)
# ---------------------------------------------------------------------------

#: dataset 164's unit codes
UNIT_CODES = {1: "SI", 2: "BG", 3: "MG", 4: "BA", 5: "MM", 6: "CM", 7: "IN", 8: "GM", 9: "US", 10: "MN"}


@dataclass(frozen=True)
class System:
    """A dataset 164 (``k`` its dataset number; 0: none, SI)."""

    k: int = 0
    code: int = 1
    description: str = ""
    length: float = 1.0
    force: float = 1.0

    @property
    def si(self) -> bool:
        return self.length == 1.0 and self.force == 1.0

    def factor(self, le: int, fe: int) -> float:
        """SI value / file value of a quantity with length and force exponents ``le``, ``fe``."""
        return 1.0 / (self.length ** le * self.force ** fe)

    def __str__(self) -> str:
        name = UNIT_CODES.get(self.code, str(self.code))
        d = f" {self.description.strip()!r}" if self.description.strip() else ""
        return f"dataset {self.k} (164, units {name}{d}: length factor {self.length:g}, force factor {self.force:g})"


SI = System()


def unit_system(ds: Mapping[str, Any], k: int, where: str) -> System:
    """The unit system of a dataset 164 as pyuff reads it."""
    try:
        length, force = float(ds.get("length", 1.0)), float(ds.get("force", 1.0))
        code = int(ds.get("units_code", 1))
    except (TypeError, ValueError):
        raise ValueError(f"{where}: dataset {k} (164, units): unit factors {ds.get('length')!r}, "
                         f"{ds.get('force')!r} are not numbers — malformed UFF file") from None
    if not (math.isfinite(length) and length > 0 and math.isfinite(force) and force > 0):
        raise ValueError(f"{where}: dataset {k} (164, units): unit factors must be finite and positive, got "
                         f"length {length!r}, force {force!r}")
    return System(k, code, str(ds.get("units_description", "")), length, force)


# ---------------------------------------------------------------------------
# one record: the factors to SI, the quantity
# ---------------------------------------------------------------------------

_AXES = {"abscissa": "abscissa (record 8)", "ordinate": "ordinate (record 9)",
         "orddenom": "ordinate denominator (record 10)"}


def units_label(ds: Mapping[str, Any], prefix: str) -> str:
    return str(ds.get(f"{prefix}_axis_units_lab") or "").strip()


def _exps(ds: Mapping[str, Any], prefix: str) -> tuple[int, int]:
    try:
        return int(ds.get(f"{prefix}_len_unit_exp") or 0), int(ds.get(f"{prefix}_force_unit_exp") or 0)
    except (TypeError, ValueError):
        return 0, 0


def axis_unit(ds: Mapping[str, Any], prefix: str, k: int, where: str) -> Unit | None:
    """The unit the label of one of records 8-10 names (None: none), refused naming it when unknown."""
    lab = units_label(ds, prefix)
    try:
        return parse(lab)
    except ValueError as exc:
        why = ("a character that is not UTF-8 text, e.g. a Windows-1252 '²': write ^2" if "\ufffd" in lab else
               str(exc))
        raise ValueError(f"{where}: dataset {k}: the {_AXES[prefix]} units label {lab!r} is not a unit fbsfast "
                         f"reads ({why}); the values cannot be taken as SI — convert the file, or write the unit "
                         "(e.g. m/s^2, g, mm/s, N, lbf, Pa, g^2/Hz)") from None


def axis_factor(ds: Mapping[str, Any], prefix: str, units: System, k: int, where: str) -> float:
    """SI value / file value of one of records 8-10, from its label and the unit system, refused where they disagree."""
    unit = axis_unit(ds, prefix, k, where)
    le, fe = _exps(ds, prefix)
    by_system = units.factor(le, fe)
    if unit is None:
        return by_system
    if by_system == 1.0 or math.isclose(unit.factor, by_system, rel_tol=1e-9):
        return unit.factor
    raise ValueError(
        f"{where}: dataset {k}: the {_AXES[prefix]} units label {units_label(ds, prefix)!r} "
        f"(×{unit.factor:.10g} to SI) "
        f"and {units} with the record's exponents (length {le}, force {fe}: ×{by_system:.10g}) disagree; "
        "cannot tell the unit of the values — correct the label or the units dataset")


def record_scale(ds: Mapping[str, Any], units: System, k: int, where: str) -> tuple[float, float]:
    """(abscissa, ordinate) factors to SI of a dataset 58; the ordinate is ordinate / denominator."""
    x = axis_factor(ds, "abscissa", units, k, where)
    ab = axis_unit(ds, "abscissa", k, where)
    if ab is not None and ab.dims not in (_FREQ, _T):
        raise ValueError(f"{where}: dataset {k}: the abscissa units label {units_label(ds, 'abscissa')!r} is neither "
                         "a frequency (Hz) nor a time (s)")
    return x, axis_factor(ds, "ordinate", units, k, where) / axis_factor(ds, "orddenom", units, k, where)


def units_text(ds: Mapping[str, Any], units: System = SI) -> str:
    """The ordinate's units as the file writes them: ``label`` or ``label / denominator
    label`` (a blank label: the unit system of ``units``)."""
    o, d = units_label(ds, "ordinate"), units_label(ds, "orddenom")
    if parse_or_none(o) is None and not units.si:
        o = f"{o or 'NONE'} in {UNIT_CODES.get(units.code, units.code)} units (dataset {units.k})"
    return (o or "NONE") if parse_or_none(d) is None else f"{o} / {d}"


class UnitsWarning(UserWarning):
    """A UFF file's values were converted to SI from the units it declares."""


def say_converted(where: str, converted: Mapping[tuple[str, float, float], list[int]]) -> str:
    """One warning (and log line) for every conversion a reader made: the
    units, the factors, the datasets. Returns the text."""
    parts = []
    for (text, fx, fy), ks in converted.items():
        sets = f"dataset {ks[0]}" if len(ks) == 1 else f"datasets {ks[0]}…{ks[-1]} ({len(ks)})"
        xs = f", abscissa ×{fx:.10g}" if fx != 1.0 else ""
        parts.append(f"{text} → SI ×{fy:.10g}{xs} ({sets})")
    msg = f"{where}: values converted to SI from the units the file declares: " + "; ".join(parts)
    log.info(msg)
    warnings.warn(msg, UnitsWarning, stacklevel=4)
    return msg


def parse_or_none(lab: str) -> Unit | None:
    try:
        return parse(lab)
    except ValueError:
        return None


# the response a dimension measures (translation and rotation alike)
_RESPONSE = {_L: "displacement", _add(_L, _T, -1): "velocity", _ACC: "acceleration",
             _A: "displacement", _add(_A, _T, -1): "velocity", _add(_A, _T, -2): "acceleration",
             _FORCE: "force", _MOMENT: "force", _PRESSURE: "pressure"}
#: record 9's specific data type -> the response it says
TYPE_RESPONSE = {8: "displacement", 11: "velocity", 12: "acceleration", 13: "force", 9: "force", 15: "pressure"}
GENERAL = 1
#: specific data types that say nothing (0 unknown, 1 general)
SILENT_TYPES = (0, GENERAL)
_TYPE_NAMES = {0: "unknown", 1: "general"}
_FRF_FUNCS = (4, 5)  # FRF, transmissibility: ordinate / excitation
_POWER_FUNCS = (2, 3, 9)  # auto-, cross-spectrum, PSD: a product of two responses (per Hz for a density)


def _half(d: Dims) -> Dims | None:
    return (d[0] // 2, d[1] // 2, d[2] // 2, d[3] // 2) if all(x % 2 == 0 for x in d) else None


def label_response(ds: Mapping[str, Any], func: int) -> str | None:
    """The response the units labels of a dataset 58 of function type
    ``func`` say (``None``: they say none, or no single one — a
    cross-spectrum of two quantities)."""
    num = parse_or_none(units_label(ds, "ordinate"))
    if num is None:
        return None
    den = parse_or_none(units_label(ds, "orddenom"))
    if func in _FRF_FUNCS:
        if den is not None:  # the label holds the response, record 10 the excitation
            return _RESPONSE.get(num.dims) if den.dims in (_FORCE, _MOMENT) else None
        if num.dims in _RESPONSE and num.dims not in (_FORCE, _MOMENT):
            return _RESPONSE[num.dims]
        for exc in (_FORCE, _MOMENT):  # the FRF's whole unit in the label, e.g. (1/N)*(m/s^2)
            r = _RESPONSE.get(_add(num.dims, exc))
            if r is not None:
                return r
        return None
    if func in _POWER_FUNCS:
        for d in (num.dims, _add(num.dims, _T, -1)):  # a power, or a density (/Hz: × s)
            h = _half(d)
            if h is not None and h in _RESPONSE:
                return _RESPONSE[h]
        return None
    return _RESPONSE.get(num.dims)


def quantities(ds: Mapping[str, Any], func: int) -> tuple[str | None, str | None]:
    """(what record 9's specific data type says, what the units labels say)
    of a dataset 58: a response name or None; a type that is no response
    (stress, temperature…) is returned as ``"<type>"``, for the reader to refuse."""
    t = ds.get("ordinate_spec_data_type", 0)
    by_type = TYPE_RESPONSE.get(t) if t not in SILENT_TYPES else None
    if by_type is None and t not in SILENT_TYPES:
        by_type = f"<{t}>"
    return by_type, label_response(ds, func)


def is_excitation(unit: Unit) -> bool:
    """A force or a moment: what an FRF's denominator measures."""
    return unit.dims in (_FORCE, _MOMENT)


def holds_excitation(unit: Unit) -> bool:
    """A unit that is a response over a force or a moment: an FRF's whole unit (``(1/N)*(m/s^2)``)."""
    return unit.dims not in _RESPONSE and any(_add(unit.dims, e) in _RESPONSE for e in (_FORCE, _MOMENT))


def silence(ds: Mapping[str, Any]) -> str:
    """Why a record says no quantity: its record 9 type and units label."""
    t = ds.get("ordinate_spec_data_type", 0)
    name = _TYPE_NAMES.get(t, "not a response") if isinstance(t, int) else "?"
    lab = units_label(ds, "ordinate") or "NONE"
    return f"record 9's specific data type is {t} ({name}) and its units label {lab!r} names no response"

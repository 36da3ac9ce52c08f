"""Two calibrations of one IMU side by side: each parameter's change against the joint σ.

The change of a parameter between results A (earlier) and B is judged against
σ_joint = sqrt(σ_A² + σ_B²), the 1σ of the difference of two independent estimates.  A change
beyond :data:`FLAG_SIGMA` (3) joint σ is flagged and said in words ("gyro x scale moved
+12 ppm (5σ) since 2026-03-02").  A parameter that either result does not determine gets no
number: a change of a value kept at its initial value says nothing about the IMU.

Pure: the inputs are the results' ``parameters`` lists (``benchd-result/1``, human units),
iterated generically, so parameters beyond the 30 of the model (e.g. temperature
coefficients) are compared the same way when both results carry them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

FLAG_SIGMA = 3.0


@dataclass(frozen=True)
class ParameterChange:
    name: str
    unit: str
    a: float | None  # estimate in A (human units), None when absent
    b: float | None
    change: float | None  # b - a, None when not determined in one of them
    sigma_joint: float | None
    z: float | None  # change / sigma_joint
    flagged: bool
    words: str

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "unit": self.unit, "a": self.a, "b": self.b,
                "change": self.change, "sigma_joint": self.sigma_joint, "z": self.z,
                "flagged": self.flagged, "words": self.words}


@dataclass(frozen=True)
class Comparison:
    since: str  # label of A (its date)
    until: str  # label of B
    changes: tuple[ParameterChange, ...]

    @property
    def flagged(self) -> tuple[ParameterChange, ...]:
        return tuple(c for c in self.changes if c.flagged)

    def to_dict(self) -> dict[str, Any]:
        return {"since": self.since, "until": self.until, "flag_sigma": FLAG_SIGMA,
                "changes": [c.to_dict() for c in self.changes],
                "flagged": [c.words for c in self.flagged]}


def spoken(name: str) -> str:
    """``gyro.scale.x`` -> ``gyro x scale``; ``accel.lever_arm.y`` -> ``accel y lever arm``;
    ``gyro.scale.x.k1`` -> ``gyro x scale temperature coefficient k1``; names of other
    shapes are kept, dots and underscores as spaces."""
    parts = name.split(".")
    if len(parts) == 3:
        return f"{parts[0]} {parts[2]} {parts[1].replace('_', ' ')}"
    if len(parts) == 4 and parts[3] in ("k1", "k2"):  # solver.thermal's coefficients
        return (f"{parts[0]} {parts[2]} {parts[1].replace('_', ' ')} temperature "
                f"coefficient {parts[3]}")
    return name.replace(".", " ").replace("_", " ")


def _number(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _fmt(x: float) -> str:
    return f"{x:+.3g}" if abs(x) < 1000 else f"{x:+.0f}"


def _by_name(params: Sequence[Mapping[str, Any]], where: str) -> dict[str, Mapping[str, Any]]:
    out: dict[str, Mapping[str, Any]] = {}
    if not isinstance(params, Sequence):
        raise ValueError(f"{where}.parameters: expected a list")
    for i, p in enumerate(params):
        if not isinstance(p, Mapping) or not isinstance(p.get("name"), str):
            raise ValueError(f"{where}.parameters[{i}]: expected an object with a name")
        out[p["name"]] = p
    return out


def compare_parameters(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]],
                       since: str = "A", until: str = "B") -> Comparison:
    """Compare two ``parameters`` lists (each item: name, unit, estimate, sigma, determined);
    A is the earlier result.  Parameters in only one of them are said to be so."""
    pa, pb = _by_name(a, "A"), _by_name(b, "B")
    names = list(pa) + [n for n in pb if n not in pa]
    out = []
    for n in names:
        x, y = pa.get(n), pb.get(n)
        unit = str((x or y or {}).get("unit") or "")
        ea = _number(x.get("estimate")) if x else None
        eb = _number(y.get("estimate")) if y else None
        if x is None or y is None:
            where = since if x is None else until
            out.append(ParameterChange(n, unit, ea, eb, None, None, None, False,
                                       f"{spoken(n)}: not in the result of {where}"))
            continue
        sa, sb = _number(x.get("sigma")), _number(y.get("sigma"))
        undetermined = [lbl for lbl, p, s, e in ((since, x, sa, ea), (until, y, sb, eb))
                        if p.get("determined") is False or s is None or e is None]
        if undetermined:
            out.append(ParameterChange(
                n, unit, ea, eb, None, None, None, False,
                f"{spoken(n)}: not determined in the result of {' and '.join(undetermined)}"
                "; no change can be stated"))
            continue
        assert ea is not None and eb is not None and sa is not None and sb is not None
        d = eb - ea
        sj = math.hypot(sa, sb)
        z = d / sj if sj > 0 else (0.0 if d == 0 else math.copysign(math.inf, d))
        flagged = abs(z) > FLAG_SIGMA
        zs = f"{abs(z):.0f}" if abs(z) >= 10 else f"{abs(z):.1f}"
        verb = "moved" if flagged else "changed"
        words = f"{spoken(n)} {verb} {_fmt(d)} {unit} ({zs}σ) since {since}"
        if not flagged:
            words += f", within {FLAG_SIGMA:g}σ"
        out.append(ParameterChange(n, unit, ea, eb, d, sj, z, flagged, words))
    return Comparison(since, until, tuple(out))


def compare_results(a: Mapping[str, Any], b: Mapping[str, Any], since: str = "A",
                    until: str = "B") -> Comparison:
    """Two ``benchd-result/1`` documents; an IMU mismatch is refused (serial named)."""
    ia = ((a.get("campaign") or {}).get("imu") or {}).get("serial")
    ib = ((b.get("campaign") or {}).get("imu") or {}).get("serial")
    if ia is not None and ib is not None and ia != ib:
        raise ValueError(f"the results are of different IMUs ({ia!r} and {ib!r}); compare "
                         "calibrations of one IMU")
    for doc, lbl in ((a, "A"), (b, "B")):
        if "parameters" not in doc:
            raise ValueError(f"{lbl}.parameters: missing (a result written before parameter "
                             "tables; re-solve it)")
    return compare_parameters(a["parameters"], b["parameters"], since, until)


def format_comparison(c: Comparison) -> str:
    """Flagged changes first, then the table of every parameter."""
    lines = []
    if c.flagged:
        lines.append(f"{len(c.flagged)} parameter(s) moved beyond {FLAG_SIGMA:g}σ:")
        lines += [f"  {x.words}" for x in c.flagged]
    else:
        lines.append(f"no parameter moved beyond {FLAG_SIGMA:g}σ since {c.since}")
    lines.append("")
    lines.append(f"{'parameter':28s} {'unit':>14s} {'A':>12s} {'B':>12s} {'change':>12s} "
                 f"{'joint σ':>10s} {'z':>7s}")
    for x in c.changes:
        if x.change is None:
            lines.append(f"{x.name:28s} {x.unit:>14s}   {x.words.split(': ', 1)[-1]}")
            continue
        assert x.a is not None and x.b is not None and x.sigma_joint is not None
        assert x.z is not None
        mark = "  *" if x.flagged else ""
        lines.append(f"{x.name:28s} {x.unit:>14s} {x.a:12.4g} {x.b:12.4g} {x.change:+12.4g} "
                     f"{x.sigma_joint:10.3g} {x.z:+7.2f}{mark}")
    return "\n".join(lines) + "\n"

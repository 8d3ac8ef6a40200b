"""The paper's ball radius rule r = c*d and its Table 1 (Sections 5 and 6)."""
from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal

import numpy as np

from ._checks import positive_scalar

__all__ = ["ball_radius", "paper_table_1", "RadiusTable", "PAPER_C", "PAPER_D"]

#: The paper's measured average minimum distances of the pencil holder scan (Section 6), as
#: printed, and its estimate d(P') = 2*min(d(P1), d(P2)).
PAPER_D = {
    "P1": "4.62789e-2",
    "P2": "4.80166e-2",
    "P": "4.49917e-2",
    "P'": "9.25578e-2",
}

#: The constants c of Table 1 (and of the paper's experiment), 1 to 4 in steps of 0.5. Floats,
#: for computing with; :func:`paper_table_1` prints them as the paper does ("1", "1.5", ...),
#: through their shortest decimal form, which is exact for these values.
PAPER_C = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)


def ball_radius(c, d) -> float:
    """The paper's ball radius r = c * d.

    Parameters
    ----------
    c : float
        The constant, > 0. The paper finds c = 2.5 best with d = d(P') (its set (a)).
    d : float
        An average minimum distance, > 0: d(P') of the averaged cloud (set (a)) or d(P) of the
        plain union (set (b)).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``c`` or ``d`` is not a finite number > 0.

    Examples
    --------
    >>> ball_radius(2.5, 9.25578e-2)
    0.2313945
    """
    return positive_scalar(c, "c") * positive_scalar(d, "d")


def _sci(value: Decimal) -> str:
    """Format like the paper: shortest mantissa, exponent without padding (1.388367e-1)."""
    sign, digits, exp = value.normalize().as_tuple()
    mant = "".join(map(str, digits))
    e10 = len(digits) - 1 + exp
    body = mant[0] + ("." + mant[1:] if len(mant) > 1 else "")
    return ("-" if sign else "") + f"{body}e{e10}"


@dataclass(frozen=True)
class RadiusTable:
    """Ball radii for a list of constants c, for both of the paper's experiment sets.

    Attributes
    ----------
    c : (m,) float64
    r_reduced : (m,) float64
        Set (a): r = c * d(P'), for BPA on the averaged cloud.
    r_union : (m,) float64
        Set (b): r = c * d(P), for BPA on the plain union.
    text : tuple of m (str, str, str)
        The same rows computed in exact decimal arithmetic and printed as the paper prints
        them (``("1.5", "1.388367e-1", "6.748755e-2")``).
    """

    c: np.ndarray
    r_reduced: np.ndarray
    r_union: np.ndarray
    text: tuple

    def format(self) -> str:
        """The table as aligned text, one row per c."""
        rows = [("c", "set (a) r = c*d(P')", "set (b) r = c*d(P)")] + list(self.text)
        w = [max(len(r[k]) for r in rows) for k in range(3)]
        return "\n".join("  ".join(r[k].ljust(w[k]) for k in range(3)).rstrip() for r in rows)


def paper_table_1(d_reduced=PAPER_D["P'"], d_union=PAPER_D["P"], c=PAPER_C) -> RadiusTable:
    """Reproduce the paper's Table 1: r = c*d(P') (set (a)) and r = c*d(P) (set (b)).

    Parameters
    ----------
    d_reduced : str or float
        d(P'); default the paper's 9.25578e-2 = 2*d(P1). Strings are used digit for digit.
    d_union : str or float
        d(P); default the paper's 4.49917e-2.
    c : sequence of float or str
        Default :data:`PAPER_C`, 1 to 4 in steps of 0.5, the paper's constants. Each is used
        through its shortest decimal form (``str``), so 1.5 and "1.5" give the same row.

    Returns
    -------
    RadiusTable
        With the defaults, ``text`` matches every number printed in the paper's Table 1.

    Raises
    ------
    ValueError
        A d or c is not a finite number > 0.
    """
    for name, v in (("d_reduced", d_reduced), ("d_union", d_union)):
        positive_scalar(v, name)
    for k, v in enumerate(c):
        positive_scalar(v, f"c[{k}]")
    dr, du = Decimal(str(d_reduced)), Decimal(str(d_union))
    cs = [Decimal(str(v)) for v in c]
    text = tuple((format(ci.normalize(), "f"), _sci(ci * dr), _sci(ci * du)) for ci in cs)
    return RadiusTable(
        c=np.array([float(v) for v in cs]),
        r_reduced=np.array([float(v * dr) for v in cs]),
        r_union=np.array([float(v * du) for v in cs]),
        text=text,
    )

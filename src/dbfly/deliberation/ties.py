"""Threshold comparisons of the label rules, decided as exact arithmetic would.

The rules compare derived quantities with thresholds (kappa > eps_kappa, dx_K > eps_f, ...).
On the data's round numbers float64 leaves residues: a constant-speed segment gives
kappa = m_1 - m_K = 5.6e-17 instead of 0, and 5 x 0.1 m sums to 0.5000000000000001 > eps_f.
Exact arithmetic says kappa = 0 is not > 0, so a value within TIE_TOL of its threshold counts
as equal to it. TIE_TOL is far below every threshold (the smallest non-zero one is 0.25 m;
angles are ~0.26 rad) and far above the rounding of the label arithmetic (~1e-13 at 1 km)."""
from __future__ import annotations

TIE_TOL = 1e-9


def gt(a, b):
    """a > b, a tie within TIE_TOL being no."""
    return a > b + TIE_TOL


def lt(a, b):
    """a < b, a tie within TIE_TOL being no."""
    return a < b - TIE_TOL


def ge(a, b):
    """a >= b, a tie within TIE_TOL being yes."""
    return a >= b - TIE_TOL


def le(a, b):
    """a <= b, a tie within TIE_TOL being yes."""
    return a <= b + TIE_TOL

"""Numbers as a reader sees them: rounded to their uncertainty, one scientific format throughout.

Pure functions on plain floats; the HTML report and its method paragraph use only these, so every
quantity (gamma included) is written the same way everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Significant digits kept of an interval's width; the value is rounded at the same decimal place.
WIDTH_DIGITS = 2

#: Significant digits of a number shown without an uncertainty (priors, settings, measurements).
PLAIN_DIGITS = 3

#: Magnitudes shown without a power of ten: SCI_BELOW <= |x| < SCI_ABOVE.
SCI_BELOW, SCI_ABOVE = 1e-3, 1e4

_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")
_DASH = "\u2013"  # en dash, for ranges


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _no_negative_zero(text: str) -> str:
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def decimals_for_width(width: float, digits: int = WIDTH_DIGITS) -> int | None:
    """Decimal places that keep ``digits`` significant digits of ``width`` (negative: round to tens,
    hundreds...); None when the width is zero or not finite."""
    if not (_finite(width) and width > 0):
        return None
    return digits - 1 - math.floor(math.log10(width))


def round_by_width(value: float, width: float, digits: int = WIDTH_DIGITS) -> str:
    """``value`` rounded at the decimal place of the ``digits``-th significant digit of ``width``.

    round_by_width(0.4174, 0.34) == "0.42"; round_by_width(94123, 41000) == "94000". Without a usable
    width the value keeps PLAIN_DIGITS significant digits."""
    if not _finite(value):
        return _DASH
    n = decimals_for_width(width, digits)
    if n is None:
        return significant(value)
    if n >= 0:
        return _no_negative_zero(f"{value:.{n}f}")
    step = 10 ** (-n)
    return _no_negative_zero(f"{round(value / step) * step:.0f}")


def significant(value: float, digits: int = PLAIN_DIGITS) -> str:
    """``value`` to ``digits`` significant digits in positional notation, trailing zeros dropped
    (1234.5 -> '1230', 0.0200 -> '0.02'; Python's 'g' would write 1e+03)."""
    if not _finite(value):
        return _DASH
    if value == 0:
        return "0"
    n = digits - 1 - math.floor(math.log10(abs(value)))
    text = f"{round(value, n):.{max(n, 0)}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return _no_negative_zero(text)


def power_of_ten(value: float) -> int:
    """The exponent factored out when ``value`` is written in scientific form (0: written plainly)."""
    if not _finite(value) or value == 0 or SCI_BELOW <= abs(value) < SCI_ABOVE:
        return 0
    return math.floor(math.log10(abs(value)))


def times_ten(exponent: int) -> str:
    """' × 10⁴' for exponent 4 (no-break spaces: it never wraps away from its number), '' for 0."""
    return f"\u00a0\u00d7\u00a010{str(exponent).translate(_SUPERSCRIPT)}" if exponent else ""  # no-break spaces


def format_number(value, digits: int = PLAIN_DIGITS) -> str:
    """A number without an uncertainty: ``digits`` significant digits, a power of ten outside
    [SCI_BELOW, SCI_ABOVE). Integers stay integers (a count, a seed)."""
    if isinstance(value, bool) or value is None:
        return _DASH if value is None else ("yes" if value else "no")
    if isinstance(value, int):
        return str(value)
    if not _finite(value):
        return _DASH
    e = power_of_ten(value)
    return significant(value / 10.0**e, digits) + times_ten(e)


def format_with_sd(value, sd, digits: int = WIDTH_DIGITS) -> str:
    """'0.28 ± 0.05': value and sd rounded at the sd's ``digits``-th significant digit (the value
    alone, at PLAIN_DIGITS, when the sd is zero or missing). A shared power of ten goes last."""
    if not _finite(value):
        return _DASH
    if not (_finite(sd) and sd > 0):
        return format_number(value)
    e = power_of_ten(value)
    scale = 10.0**e
    body = f"{round_by_width(value / scale, sd / scale, digits)} \u00b1 {round_by_width(sd / scale, sd / scale, digits)}"
    return f"({body}){times_ten(e)}" if e else body


@dataclass(frozen=True)
class Estimate:
    """A posterior median with its 68 % and 90 % intervals, rounded together at the 68 % width.

    ``exponent``: the power of ten factored out of all five (0: none); the texts are mantissas."""

    median: str
    lo68: str
    hi68: str
    lo90: str
    hi90: str
    exponent: int

    @property
    def interval68(self) -> str:
        return f"{self.lo68}{_DASH}{self.hi68}"

    @property
    def interval90(self) -> str:
        return f"{self.lo90}{_DASH}{self.hi90}"

    def sentence(self, unit: str = "") -> str:
        """'0.42 µm (68 %: 0.28–0.62, 90 %: 0.21–0.79)', the power of ten and unit after the brackets."""
        tail = times_ten(self.exponent) + (f" {unit}" if unit else "")
        return f"{self.median} (68 %: {self.interval68}, 90 %: {self.interval90}){tail}"


def estimate(q05: float, q16: float, median: float, q84: float, q95: float, digits: int = WIDTH_DIGITS) -> Estimate:
    """Round the five quantiles at the ``digits``-th significant digit of the 68 % width q84 - q16."""
    e = power_of_ten(median)
    scale = 10.0**e
    width = (q84 - q16) / scale
    texts = [round_by_width(q / scale, width, digits) for q in (median, q16, q84, q05, q95)]
    return Estimate(*texts, exponent=e)


def quantile_texts(q05, q16, median, q84, q95, digits: int = WIDTH_DIGITS) -> tuple[tuple[str, ...], int]:
    """The five quantiles in the order 5 / 16 / 50 / 84 / 95 %, rounded as :func:`estimate`, and the
    shared power of ten."""
    est = estimate(q05, q16, median, q84, q95, digits)
    return (est.lo90, est.lo68, est.median, est.hi68, est.hi90), est.exponent

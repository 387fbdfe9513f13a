"""Rounding to the uncertainty and the one scientific format of the report (shellinfer.report.numbers)."""

import pytest

from shellinfer.report.numbers import estimate, format_number, format_with_sd, quantile_texts, round_by_width

NB = "\u00a0"  # the power of ten is joined by no-break spaces


@pytest.mark.parametrize(
    "value, width, expected",
    [
        (0.4174, 0.34, "0.42"),  # two significant digits of the width: hundredths
        (0.2056, 0.34, "0.21"),
        (0.011123, 0.0087, "0.0111"),
        (2.449, 1.0, "2.4"),
        (94123.0, 41000.0, "94000"),  # a wide interval rounds to thousands
        (37.0733, 0.1251, "37.07"),
        (-0.001, 0.5, "0.00"),  # never "-0.00"
        (0.27561, 0.0, "0.276"),  # no width: three significant digits
        (0.27561, float("nan"), "0.276"),
    ],
)
def test_round_by_width(value, width, expected):
    assert round_by_width(value, width) == expected


def test_estimate_rounds_all_quantiles_at_the_68_percent_width():
    est = estimate(0.206, 0.27, 0.4174, 0.63, 0.7935)
    assert (est.median, est.interval68, est.interval90, est.exponent) == ("0.42", "0.27\u20130.63", "0.21\u20130.79", 0)
    assert est.sentence("\u00b5m") == "0.42 (68 %: 0.27\u20130.63, 90 %: 0.21\u20130.79) \u00b5m"


def test_large_numbers_share_one_power_of_ten():
    est = estimate(4.3e4, 6.1e4, 9.4e4, 1.4e5, 2.0e5)
    assert est.exponent == 4 and (est.median, est.lo68, est.hi68) == ("9.4", "6.1", "14.0")
    assert est.sentence().endswith(f"{NB}\u00d7{NB}10\u2074")
    texts, e = quantile_texts(4.3e4, 6.1e4, 9.4e4, 1.4e5, 2.0e5)
    assert e == 4 and [float(t) for t in texts] == sorted(float(t) for t in texts)


def test_plain_numbers():
    assert format_number(470000.0) == f"4.7{NB}\u00d7{NB}10\u2075"
    assert format_number(800.0) == "800"
    assert format_number(0.02) == "0.02"
    assert format_number(7) == "7"
    assert format_number(float("nan")) == "\u2013"


def test_value_with_sd():
    assert format_with_sd(0.27561, 0.04882) == "0.276 \u00b1 0.049"
    assert format_with_sd(37.0733, 0.1251) == "37.07 \u00b1 0.13"
    assert format_with_sd(0.27561, 0.0) == "0.276"  # a zero sd is not printed
    assert format_with_sd(0.27561, None) == "0.276"


@pytest.mark.parametrize("value, expected", [(1000.0000000000002, "1000"), (1234.5, "1230"), (0.0200, "0.02"),
                                             (-0.5, "-0.5"), (1e11, "1\u00a0\u00d7\u00a010\u00b9\u00b9")])
def test_plain_numbers_never_use_python_exponents(value, expected):
    assert format_number(value) == expected and "e+" not in format_number(value)

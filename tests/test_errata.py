"""Every number in docs/errata.md is recomputed here: the docs cannot drift from the code."""

import math
import pathlib
import re

import pytest

import fitkit

ERRATA = pathlib.Path(__file__).resolve().parents[1] / "docs" / "errata.md"


def _rows():
    rows = {}
    for line in ERRATA.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and re.fullmatch(r"-?\d+\.\d+", cells[2] or "x"):
            rows[cells[0]] = (float(cells[2]), float(cells[4]))
    return rows


def _printed9(n):
    return 8 * math.pi * (n - 2 ** (-n / 2)) / ((n + 2) * (n + 4))


def _unit_cubic(k):
    return fitkit.CosCubic(*[1.0 if j == k else 0.0 for j in range(4)])


def _unit_quad(k):
    return fitkit.CosQuadratic(*[1.0 if j == k else 0.0 for j in range(3)])


S = 2**-0.5
EXPECTED = {
    **{f"eq. 9, n = {n}": (_printed9(n), lambda n=n: fitkit.BlinnPhong(float(n)).normal_albedo())
       for n in (0, 1, 2, 3, 10, 100)},
    "eq. 11 (a·u³ term, per unit a)": (math.pi * (24 - 2**1.5) / 35, lambda: fitkit.BlinnPhong(3.0).normal_albedo()),
    "eq. 12 (b·u² term)": (math.pi / 2, lambda: fitkit.BlinnPhong(2.0).normal_albedo()),
    "eq. 13 (c·u term)": (8 * math.pi * (1 - S) / 15, lambda: fitkit.BlinnPhong(1.0).normal_albedo()),
    "eq. 14 (d term)": (math.pi, lambda: fitkit.BlinnPhong(0.0).normal_albedo()),
    "eq. 15, a-coefficient": (3 * math.pi * (48 - S) / 210, lambda: _unit_cubic(0).normal_albedo()),
    "eq. 15, b-coefficient": (105 * math.pi / 210, lambda: _unit_cubic(1).normal_albedo()),
    "eq. 15, c-coefficient": (112 * math.pi * (1 - S) / 210, lambda: _unit_cubic(2).normal_albedo()),
    "eq. 15, d-coefficient": (math.pi, lambda: _unit_cubic(3).normal_albedo()),
    "eq. 16, x-coefficient": (15 * math.pi / 30, lambda: _unit_quad(0).normal_albedo()),
    "eq. 16, y-coefficient": (16 * math.pi * (1 - S) / 30, lambda: _unit_quad(1).normal_albedo()),
    "eq. 16, z-coefficient": (math.pi, lambda: _unit_quad(2).normal_albedo()),
}


def test_table_has_every_row():
    assert set(_rows()) == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_row(name):
    printed_doc, correct_doc = _rows()[name]
    printed, correct = EXPECTED[name]
    assert printed_doc == pytest.approx(printed, abs=1e-9)
    assert correct_doc == pytest.approx(float(correct()), abs=1e-9)


def test_printed_eq9_is_minus_pi_at_zero():
    assert _printed9(0) == pytest.approx(-math.pi)
    assert float(fitkit.BlinnPhong(0.0).normal_albedo()) == pytest.approx(math.pi, rel=1e-15)

"""Polynomial approximations of cosⁿ lobes, their tables and charts (issue 4)."""

import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import fitkit
from fitkit._approx._minimax import monomial_albedos

from .helpers import seed_normal_albedo_reference

# Measured limits (docs/approximation.md): the issue's bounds for degrees 3–5; degree 2
# cannot reach the issue's 6 % with the exact-energy constraint (7.57 % at n = 1000;
# 5.77 % without it, checked below), so its bound here is the measured optimum.
BOUNDS = {2: 0.0760, 3: 0.020, 4: 0.009, 5: 0.003}


DOCS_TABLES = pathlib.Path(__file__).resolve().parents[1] / "docs" / "tables"


@pytest.fixture(scope="module")
def fits():
    return {(k, n): fitkit.approximate(("blinn", n), k) for k in BOUNDS for n in (1.0, 10.0, 100.0, 1000.0)}


class TestApproximate:
    def test_error_bounds(self, fits):
        for (k, n), a in fits.items():
            assert a.metrics.max_error <= BOUNDS[k], (k, n, a.metrics.max_error)
        # near the minimax limit for large n, not just below the bound
        assert 0.015 < fits[(3, 1000.0)].metrics.max_error < 0.0172
        assert 0.006 < fits[(4, 1000.0)].metrics.max_error < 0.0082

    def test_energy_exact(self, fits):
        for (k, n), a in fits.items():
            target = float(fitkit.normal_albedo(fitkit.BlinnPhong(n)))
            got = float(fitkit.normal_albedo(a.lobe))
            assert abs(got - target) <= 1e-12 * target, (k, n)
            assert a.metrics.energy_error <= 1e-12
            assert abs(a.normalization * got - 1.0) <= 1e-12

    def test_nonnegative_and_continuous(self, fits):
        for (k, n), a in fits.items():
            assert isinstance(a.lobe, fitkit.PolyLobe)
            assert a.lobe.min_on_support() >= -1e-12, (k, n)
            assert a.coeffs[0] == 0.0  # value 0 at the cutoff
            assert a.coeffs[1] >= 0.0
            assert 0.0 <= a.cutoff < 1.0
        # cutoffs grow with n like ε^{1/n}
        assert fits[(3, 10.0)].cutoff < fits[(3, 100.0)].cutoff < fits[(3, 1000.0)].cutoff

    def test_lobe_evaluates_like_profile(self, fits):
        a = fits[(4, 100.0)]
        theta = np.array([0.0, 0.05, 0.1, 0.2])
        h = np.stack([np.sin(theta), 0 * theta, np.cos(theta)], -1)  # wi = wo = H
        got = np.asarray(a.lobe(h, h))
        np.testing.assert_allclose(got, a.profile(np.cos(theta)), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.profile(np.cos(theta)), np.cos(theta) ** 100, atol=0.0075)

    def test_c1(self):
        a = fitkit.approximate(("blinn", 100.0), 4, c1=True)
        assert a.coeffs[0] == 0.0 and a.coeffs[1] == 0.0
        assert a.lobe.min_on_support() >= -1e-12
        assert a.metrics.max_error < 0.02
        assert a.metrics.energy_error < 1e-12

    def test_without_energy_constraint_reaches_issue_bound(self):
        free = fitkit.approximate(("blinn", 1000.0), 2, match_energy=False)
        assert free.metrics.max_error < 0.06

    def test_seed_forms_break_down(self):
        low = fitkit.approximate(("blinn", 5.0), form="coscubic")
        high = fitkit.approximate(("blinn", 50.0), form="coscubic", method="lstsq")
        assert isinstance(low.lobe, fitkit.CosCubic) and low.cutoff == 0.0
        assert low.metrics.max_error < 0.04
        assert high.metrics.max_error > 0.40  # the issue's statement, measured
        assert low.lobe.min_on_support() >= -1e-12
        assert abs(low.metrics.energy_error) < 1e-12
        quad = fitkit.approximate(("blinn", 10.0), form="cosquad")
        assert isinstance(quad.lobe, fitkit.CosQuadratic)

    def test_schlick_heavy_tail(self):
        m = fitkit._approx.lobe_metrics(("blinn", 100.0), fitkit.Schlick(100.0))
        assert m.tail_error > 1e-2  # leaks where cosⁿ is < 1e-3 of its peak
        assert m.max_error > 0.3

    def test_other_targets(self):
        ph = fitkit.approximate(fitkit.Phong(30.0), 3)
        assert abs(float(fitkit.normal_albedo(ph.lobe)) - 2 * np.pi / 32) < 1e-12
        assert ph.metrics.max_error < 0.02
        gg = fitkit.approximate(("ggx", 0.3), 4, max_albedo=True)
        assert gg.metrics.energy_error < 1e-12
        # unit albedo at normal incidence; an N·H lobe fitted to GGX gains energy at grazing
        assert gg.metrics.max_albedo >= 1.0 - 1e-9
        assert gg.metrics.max_albedo_theta > 1.0

    def test_monomial_albedos_match_closed_form(self):
        for u0 in (0.0, 0.3, 0.9):
            a = monomial_albedos(3, u0)
            for k in range(4):
                c = np.zeros(4)
                c[k] = 1.0
                assert a[k] == pytest.approx(float(fitkit.normal_albedo(fitkit.PolyLobe(c, u0))), rel=1e-13)

    @pytest.mark.parametrize("kw, match", [
        (dict(form="spline"), "form"), (dict(method="remez"), "method"), (dict(form="coscubic", c1=True), "c1"),
    ])
    def test_bad_arguments(self, kw, match):
        with pytest.raises(ValueError, match=match):
            fitkit.approximate(("blinn", 10.0), 3 if "form" not in kw else None, **kw)
        with pytest.raises(ValueError, match="kind must be one of"):
            fitkit.approximate(("cook", 10.0), 3)


@pytest.fixture(scope="module")
def table():
    return fitkit.approximation_table(np.geomspace(4.0, 400.0, 5), 3)


class TestTables:
    def test_rows_are_what_they_claim_by_independent_measures(self, table):
        """Each row, judged without fitkit's own metric code: unit normal albedo by the seed's own integral
        (scipy, in the seed's variable α), and the stored max error re-measured on a dense u grid against
        (N·H)ⁿ normalised by the same independent integral; a fit of fewer degrees of freedom is worse."""
        u = np.linspace(0.0, 1.0, 400_001)
        for i in range(len(table.exponents)):
            n, u0, norm, c = float(table.exponents[i]), float(table.cutoffs[i]), float(table.normalization[i]), \
                table.coeffs[i]

            def row(x, c=c, u0=u0, norm=norm):
                return norm * np.polyval(c[::-1], (x - u0) / (1 - u0)) * (x >= u0)

            assert seed_normal_albedo_reference(row, u0) == pytest.approx(1.0, rel=1e-9)
            g = u**n / seed_normal_albedo_reference(lambda x, n=n: x**n)
            err = np.max(np.abs(row(u) - g)) / np.max(g)
            assert err == pytest.approx(float(table.max_error[i]), rel=1e-3), (n, err, table.max_error[i])
            quadratic = fitkit.approximate(("blinn", n), 2).metrics.max_error
            assert err < quadratic

    def test_interpolation_error_in_metadata(self, table):
        it = table.metadata["interpolation"]
        assert it["midpoints"] == 4
        assert 0.0 < it["max_error"] < 0.05 and np.isfinite(it["energy_error"])
        c, u0, norm = table.interpolate(table.exponents[2])
        np.testing.assert_allclose(c, table.coeffs[2], atol=1e-15)
        assert fitkit.normal_albedo(table.lobe(table.exponents[3])) == pytest.approx(1.0, rel=1e-12)

    def test_json_round_trip(self, table, tmp_path):
        p = table.write(tmp_path / "t.json")
        back = fitkit.read_approximation_table(p)
        np.testing.assert_array_equal(back.coeffs, table.coeffs)
        np.testing.assert_array_equal(back.cutoffs, table.cutoffs)
        assert back.metadata["degree"] == 3
        doc = json.loads(p.read_text())
        doc["magic"] = "nope"
        (tmp_path / "bad.json").write_text(json.dumps(doc))
        with pytest.raises(ValueError, match="magic"):
            fitkit.read_approximation_table(tmp_path / "bad.json")

    def test_exr_round_trip(self, table, tmp_path):
        p = table.write(tmp_path / "t.exr")
        back = fitkit.read_approximation_table(p)
        np.testing.assert_array_equal(back.coeffs, table.coeffs.astype(np.float32))
        np.testing.assert_array_equal(back.log1m_cutoffs, table.log1m_cutoffs.astype(np.float32))
        assert back.metadata == json.loads(json.dumps(table.metadata))

    def test_c_header_compiles_and_matches(self, table, tmp_path):
        if shutil.which("gcc") is None:
            pytest.skip("gcc not on PATH")
        table.write(tmp_path / "tab.h")
        (tmp_path / "m.c").write_text(
            '#include <stdio.h>\n#include "tab.h"\nint main(void){ printf("%.9g %.9g %.9g\\n",'
            " fitkit_approx_deg3_eval(0.99f, 30.0f), fitkit_approx_deg3_eval(0.9f, 7.5f),"
            " fitkit_approx_deg3_eval(0.2f, 30.0f)); return 0; }\n")
        subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I", str(tmp_path), str(tmp_path / "m.c"),
                        "-o", str(tmp_path / "m"), "-lm"], check=True, capture_output=True)
        out = [float(x) for x in subprocess.run([str(tmp_path / "m")], check=True, capture_output=True,
                                                text=True).stdout.split()]
        for (u, n), got in zip(((0.99, 30.0), (0.9, 7.5), (0.2, 30.0)), out):
            c, u0, norm = table.interpolate(n)
            want = norm * np.polynomial.polynomial.polyval((u - u0) / (1 - u0), c) if u >= u0 else 0.0
            assert got == pytest.approx(want, rel=2e-5, abs=1e-7)

    def test_glsl_validates(self, table, tmp_path):
        if shutil.which("glslangValidator") is None:
            pytest.skip("glslangValidator not on PATH")
        table.write(tmp_path / "tab.glsl")
        src = ("#version 450\n" + (tmp_path / "tab.glsl").read_text()
               + "layout(location=0) out vec4 o;\nvoid main(){ o = vec4(fitkit_approx_deg3_eval(0.99, 30.0)); }\n")
        (tmp_path / "t.frag").write_text(src)
        proc = subprocess.run(["glslangValidator", str(tmp_path / "t.frag")], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    def test_hlsl_validates(self, table, tmp_path):
        if shutil.which("glslangValidator") is None:
            pytest.skip("glslangValidator not on PATH (Debian: glslang-tools; CI installs it)")
        table.write(tmp_path / "tab.hlsl")
        src = ((tmp_path / "tab.hlsl").read_text()
               + "float4 main() : SV_Target { return float4(fitkit_approx_deg3_eval(0.99, 30.0), 0.0, 0.0, 1.0); }\n")
        (tmp_path / "t.hlsl").write_text(src)
        proc = subprocess.run(["glslangValidator", "-D", "-V", "-e", "main", "-S", "frag", str(tmp_path / "t.hlsl"),
                               "-o", str(tmp_path / "t.spv")], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    @pytest.mark.parametrize("name, match", [("a b", "C identifier"), ("float", "reserved"), ("gl_lobe", "reserved"),
                                             ("my__lobe", "reserved"), ("x" * 60, "at most 48"), ("lobe\u0663", "C identifier")])
    def test_symbol_names_follow_the_exporters_rule(self, table, tmp_path, name, match):
        """A table's symbol prefix is checked by the exporters' rule (valid in C, GLSL and HLSL at once): a GLSL
        keyword such as ``float`` or a ``gl_`` prefix, which a C-only check let through, is refused before writing."""
        for suffix in (".h", ".glsl", ".hlsl"):
            with pytest.raises(ValueError, match=rf"^Table.write\(name=.*{match}"):
                table.write(tmp_path / f"tab{suffix}", name=name)
        assert not list(tmp_path.iterdir())

    def test_write_tables_prefix(self, tmp_path):
        paths = fitkit.write_approximation_tables(tmp_path / "tab", exponents=(10, 100), count=2, degree=2)
        assert sorted(p.suffix for p in paths) == [".exr", ".glsl", ".h", ".hlsl", ".json"]
        assert "static const float fitkit_approx_deg2_coeffs" in (tmp_path / "tab.hlsl").read_text()
        with pytest.raises(ValueError, match="extension"):
            fitkit.read_approximation_table(tmp_path / "tab.json").write(tmp_path / "x.txt")


def test_several_tables_are_one_transaction(tmp_path, monkeypatch):
    """A failure while writing the second degree's tables leaves every previous file as it was."""
    import fitkit._approx._tables as tables

    old = {}
    for K in (2, 3):
        for ext in (".json", ".h"):
            p = tmp_path / f"tab_deg{K}{ext}"
            p.write_text(f"previous {K}{ext}\n")
            old[p] = p.read_bytes()
    real = tables.approximation_table

    def second_fails(ex, K, **kw):
        if K == 3:
            raise KeyboardInterrupt  # as Ctrl-C would, after degree 2's tables were staged
        return real(ex, K, **kw)

    monkeypatch.setattr(tables, "approximation_table", second_fails)
    with pytest.raises(KeyboardInterrupt):
        fitkit.write_approximation_tables(tmp_path / "tab", exponents=(10, 100), count=2, degree=[2, 3],
                                          formats=("json", "c"))
    assert sorted(tmp_path.iterdir()) == sorted(old)  # nothing staged left behind
    assert all(p.read_bytes() == b for p, b in old.items())
    monkeypatch.setattr(tables, "approximation_table", real)
    paths = fitkit.write_approximation_tables(tmp_path / "tab", exponents=(10, 100), count=2, degree=[2, 3],
                                              formats=("json", "c"))
    assert sorted(paths) == sorted(old) and all(p.read_bytes() != b for p, b in old.items())

def test_charts(tmp_path):
    p = fitkit.chart_error_vs_exponent(tmp_path / "e.png", exponents=[10.0, 100.0], degrees=(3,), seed=False)
    q = fitkit.chart_speed_accuracy(tmp_path / "s.png", exponents=(100.0,), cost_key="flops", degrees=(2, 3))
    for f in (p, q):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _layout_problems(fig):
    """Labels that collide in a drawn figure: point labels overlapping each other or leaving their panel, and x
    tick labels running together (the speed–accuracy chart once printed "2×10¹3×10¹4×10¹")."""
    import itertools

    renderer = fig.canvas.get_renderer()
    problems = []
    for ax in fig.axes:
        labels = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts]
        ticks = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.get_xticklabels()
                 if t.get_visible() and t.get_text()]
        for group in (labels, ticks):
            problems += [(ax.get_title(), a, b) for (a, ba), (b, bb) in itertools.combinations(group, 2)
                         if ba.overlaps(bb)]
        panel = ax.get_window_extent(renderer)
        problems += [(ax.get_title(), text, "outside its panel") for text, box in labels
                     if box.x0 < panel.x0 - 1 or box.x1 > panel.x1 + 1 or box.y0 < panel.y0 - 1 or box.y1 > panel.y1 + 1]
    return problems


def test_speed_accuracy_chart_labels_do_not_collide():
    """The chart as docs/approximation.md shows it (n = 10, 100, 1000, the measured costs): every point label
    and tick label legible — no two overlap, none leaves its panel (a computed check on the drawn figure)."""
    import matplotlib.pyplot as plt

    from fitkit._approx._charts import LABELS, form_error, speed_accuracy_figure

    # the errors as benchmarks/make_approx_docs.py computes them for the docs figure: PolyLobe rows from the
    # committed tables, the other forms fitted here
    tables = {k: fitkit.read_approximation_table(DOCS_TABLES / f"blinn_deg{k}.json") for k in range(2, 7)}
    errors = {(f, n): form_error(f, n, tables) for f in LABELS for n in (10.0, 100.0, 1000.0)}
    fig = speed_accuracy_figure(exponents=(10.0, 100.0, 1000.0), errors=errors)
    try:
        fig.canvas.draw()
        assert sum(len(ax.texts) for ax in fig.axes) >= 3 * 8  # every form labelled in every panel
        assert _layout_problems(fig) == []
        # the check itself finds a collision: two labels written at one point
        fig.axes[0].annotate("one label", (20.0, 1e-2), fontsize=7)
        fig.axes[0].annotate("another label", (20.0, 1e-2), fontsize=7)
        fig.canvas.draw()
        assert any(p[1:] == ("one label", "another label") for p in _layout_problems(fig))
    finally:
        plt.close(fig)


def _lp_lower_bound(n, L, degree=2, m=1500):
    """Discrete minimax LP at one cutoff L = n(1 − u0), independent of fitkit's search
    (benchmarks/approx_limit.py): a lower bound on the best max error at that cutoff."""
    from scipy.optimize import linprog

    x = np.linspace(0.0, 1.0, m)
    s = np.unique(np.concatenate([x, 0.5 - 0.5 * np.cos(np.pi * x)]))
    k = np.arange(1, degree + 1)
    if np.isinf(n):  # large-n limit: exp(−L(1 − s)), tail e^{−L}, energy ∫₀¹ p ds = 1/L
        g, tail, w, energy = np.exp(-L * (1.0 - s)), np.exp(-L), 1.0 / (k + 1.0), 1.0 / L
    else:  # A(p) = 8π ∫_{max(u0, 1/√2)}^1 p (2u³ − u) du (Gauss–Legendre), A(uⁿ) closed form
        u0 = 1.0 - L / n
        g, tail, a = (u0 + (1.0 - u0) * s) ** n, u0**n, 1.0 / np.sqrt(2.0)
        gx, gw = np.polynomial.legendre.leggauss(10)
        lo = max(u0, a)
        uq = lo + (1.0 - lo) * 0.5 * (gx + 1.0)
        wq = 0.5 * (1.0 - lo) * gw * 8 * np.pi * (2 * uq**3 - uq)
        w = np.array([np.sum(wq * ((uq - u0) / (1.0 - u0)) ** j) for j in k])
        energy = 8 * np.pi * (2 * (1 - a ** (n + 4)) / (n + 4) - (1 - a ** (n + 2)) / (n + 2))
    V = s[:, None] ** k
    one, zero = np.ones((s.size, 1)), np.zeros((s.size, 1))
    res = linprog(np.r_[np.zeros(degree), 1.0],
                  A_ub=np.vstack([np.hstack([V, -one]), np.hstack([-V, -one]), np.hstack([-V, zero])]),
                  b_ub=np.concatenate([g, -g, 0 * g]), A_eq=np.r_[w / energy, 0.0][None, :], b_eq=[1.0],
                  bounds=[(None, None)] * degree + [(tail, None)], method="highs")
    assert res.status == 0
    return float(res.x[-1])


def test_degree2_limit_lower_bound(fits):
    """Degree 2 cannot reach the issue's 6 % with exact energy: fitkit sits at the LP limit.

    The discrete LP relaxes the continuous problem, so its value is a lower bound at each
    cutoff; scanned across and around the optimum (L* ≈ 3.24) it stays ≥ fitkit's result.
    If a better search ever beats 7.57 %, this test fails (docs/approximation.md).
    """
    fk = fits[(2, 1000.0)]
    L_grid = np.r_[0.5, 1.0, 2.0, np.linspace(2.9, 3.6, 15), 5.0, 10.0, 20.0]
    lim = [_lp_lower_bound(np.inf, L) for L in L_grid]
    assert min(lim) >= fk.metrics.max_error - 1e-3
    assert min(lim) > 0.075  # the n → ∞ optimum, 7.62 %, well above 6 %
    near = [_lp_lower_bound(1000.0, L) for L in np.linspace(3.1, 3.4, 13)]
    # fitkit's search reaches the LP limit at n = 1000 (to 0.05 pp), and nothing is below it
    assert abs(min(near) - fk.metrics.max_error) < 5e-4
    assert min(near) >= fk.metrics.max_error - 5e-4

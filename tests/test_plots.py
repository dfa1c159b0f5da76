"""Figures: thinning keeps every extreme, the chi-square helpers match scipy.stats, and a
flight's figures come out in every format, the same from one process or two."""

import numpy as np
import pytest

import quadsmc


def test_thin_keeps_the_extremes_at_their_times():
    from quadsmc.plots.style import thin

    rng = np.random.default_rng(3)
    t = np.arange(20_001) * 1e-3
    y = np.cumsum(rng.normal(size=t.size)) + 5 * np.sign(np.sin(900 * t))  # chattering
    y[7777] = np.nan
    tt, yy = thin(t, y, points=3000)
    assert tt.size <= 3100 and np.all(np.diff(tt) > 0)
    idx = np.searchsorted(t, tt)
    assert np.array_equal(t[idx], tt) and np.array_equal(y[idx], yy, equal_nan=True)
    # every bucket's min and max survive: the envelope drawn is the data's envelope
    assert np.nanmax(yy) == np.nanmax(y) and np.nanmin(yy) == np.nanmin(y)
    k = int(np.ceil(t.size / 1500))
    for b in (0, 333, 1000):
        seg = y[b * k:(b + 1) * k]
        assert np.nanmax(seg) in yy and np.nanmin(seg) in yy
    short_t, short_y = thin(t[:100], y[:100])
    assert np.array_equal(short_y, y[:100], equal_nan=True)


def test_chi_square_helpers_match_scipy_stats():
    from scipy.stats import chi2

    from quadsmc.plots.flight import _chi2_pdf, _chi2_ppf

    for dof in (1, 6, 3000):
        p = np.array([0.025, 0.5, 0.975, 0.999])
        np.testing.assert_allclose(_chi2_ppf(p, dof), chi2.ppf(p, dof), rtol=1e-10)
        x = np.linspace(0.01, 3 * dof, 50)
        np.testing.assert_allclose(_chi2_pdf(x, dof), chi2.pdf(x, dof), rtol=1e-9, atol=1e-300)


@pytest.mark.slow
def test_flight_figures_in_every_format_from_one_or_two_processes(tmp_path):
    from quadsmc.plots import make_figures, parse_figure_formats

    sc = quadsmc.load_scenario("robust_rigid", ["simulation.duration=1.5", "metrics.settle_time=0.5"])
    result = quadsmc.simulate(sc)
    one = make_figures(result, tmp_path / "one", ("png", "svg"))
    two = make_figures(result, tmp_path / "two", ("png", "svg"), processes=2)
    names = [p.name for p in one]
    assert names == [p.name for p in two]
    stems = ["fig3_position_tracking", "fig4_attitude_tracking", "fig5_control_inputs",
             "fig6_trajectory_3d", "sliding_surfaces", "estimation_error", "nis",
             "disturbance_estimate"]
    assert names == [f"{s}.{f}" for s in stems for f in ("png", "svg")]
    for p in one + two:
        assert p.is_file() and p.stat().st_size > 5000
    # the same drawing either way (SVG text is deterministic apart from its date and ids)
    a = (tmp_path / "one" / "nis.svg").read_text().count("<path")
    b = (tmp_path / "two" / "nis.svg").read_text().count("<path")
    assert a == b > 10
    assert parse_figure_formats("png, pdf,png") == ("png", "pdf")
    with pytest.raises(ValueError, match="--figure-format.*png, pdf, svg"):
        parse_figure_formats("png,jpg")

"""The calibration's fit figures: the pitch response against the first-order lag model, and
each axle's lateral force coefficient against slip with the fitted Fiala curve."""

from __future__ import annotations

import numpy as np

from lapkit.calibrate.load_transfer import G_MPS2, lagged
from lapkit.calibrate.load_transfer import settle_s as lt_settle_s


def _figure(nrows, ncols):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.69, 8.27), layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def pitch_figure(result):
    """Measured pitch (grade removed) and the fitted model over the largest transient."""
    k_fit = next(f for f in result.fits if f.key == "load_transfer.k_1ps")
    g_fit = next(f for f in result.fits if f.key == "pitch_gradient_radpg")
    fig, axes = _figure(2, 1)
    ax_t, ax_s = axes[:, 0]
    best = max(result.pitch, key=lambda d: np.ptp(d.ax_mps2[d.weight > 0])
               if d.weight.any() else 0.0)
    dt = float(np.median(np.diff(best.t_s)))
    z = lagged(best.ax_mps2, k_fit.value, dt)
    model = g_fit.value * z / G_MPS2
    offset = float(np.median((best.pitch_rad - model)[best.weight > 0]))
    jerk = np.abs(np.gradient(best.ax_mps2))
    jerk[best.t_s < best.t_s[0] + lt_settle_s(k_fit.value)] = 0.0  # past the start's lag
    i = int(np.argmax(jerk))
    win = slice(max(i - 300, 0), i + 400)
    ax_t.plot(best.t_s[win], best.pitch_rad[win], lw=0.8, label="INS pitch − road grade")
    ax_t.plot(best.t_s[win], (model + offset)[win], lw=1.2,
              label=f"first-order model, k = {k_fit.value:.2f} 1/s")
    ax_t.plot(best.t_s[win], (g_fit.value * best.ax_mps2 / G_MPS2 + offset)[win], lw=0.8,
              ls=":", label="no lag (k → ∞)")
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel("pitch [rad] (+ nose down)")
    ax_t.set_title(f"{best.session}: the largest transient")
    ax_t.legend(fontsize=8)
    ax_t.grid(alpha=0.3)
    for d in result.pitch:
        zz = lagged(d.ax_mps2, k_fit.value, float(np.median(np.diff(d.t_s))))
        sel = d.weight > 0
        ax_s.scatter(zz[sel] / G_MPS2, d.pitch_rad[sel], s=2, alpha=0.3, rasterized=True)
    xs = np.linspace(-1.2, 0.8, 3)
    ax_s.plot(xs, g_fit.value * xs + offset, color="k", lw=1.0,
              label=f"gradient {g_fit.value:.4f} rad/g")
    ax_s.set_xlabel("lagged a_x [g]")
    ax_s.set_ylabel("pitch [rad]")
    ax_s.legend(fontsize=8)
    ax_s.grid(alpha=0.3)
    fig.suptitle(f"Load-transfer constant k = {k_fit.value:.3f} 1/s "
                 f"(95 % {k_fit.interval_95[0]:.3f}–{k_fit.interval_95[1]:.3f})")
    return fig


def tyre_figure(result):
    """Per axle: |F_y|/F_z against tan α, the fitted curve at pure slip."""
    from lapkit.model.tyre import fiala_total_force

    fig, axes = _figure(1, 2)
    for ax, axle in zip(axes[0], ("front", "rear"), strict=True):
        curve = result.curves.get(axle)
        if curve is None:
            ax.set_axis_off()
            continue
        ax.scatter(curve["tan_alpha"], curve["fy_over_fz"], s=2, alpha=0.2, rasterized=True,
                   label="measured (a_y, ṙ, geometry)")
        ta = np.linspace(-0.15, 0.15, 301)
        fz = curve["fz_mean_n"]  # the curve per unit load, at the data's mean axle load
        f = np.array([float(fiala_total_force(abs(v) + 1e-9, curve["c"], curve["mu"] * fz))
                      for v in ta]) / fz
        ax.plot(ta, -np.sign(ta) * f, color="k", lw=1.2,
                label=f"Fiala, C = {curve['c']:.0f} N/rad, μ = {curve['mu']:.3f} "
                      f"(at F_z = {fz / 1000:.1f} kN)")
        ax.set_xlim(-0.15, 0.15)
        ax.set_xlabel("tan α")
        ax.set_ylabel("F_y / F_z")
        ax.set_title(f"{axle} axle")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("Axle lateral force against slip")
    return fig

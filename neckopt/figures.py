"""Figures: workspace maps and the paper's Figs. 6-8 (for any number of cables). Each returns PNG bytes.

matplotlib's object API with the Agg canvas: no pyplot, no global backend switch, so importing
this module leaves the caller's matplotlib setup alone and holds no figure registry.
"""
from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _figure(**kw) -> Figure:
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _absmax(Z) -> float:
    """Largest finite |Z| for a symmetric colour scale; 1 when there is none (all NaN or zero)."""
    finite = np.abs(np.asarray(Z, dtype=float))
    finite = finite[np.isfinite(finite)]
    return float(finite.max()) if finite.size and finite.max() > 0 else 1.0


def _closed(ts, Z):
    """Append theta_s = 2 pi so maps close around the circle."""
    return np.append(ts, 2 * np.pi), np.concatenate([Z, Z[:, :1]], axis=1)


def polar_margin(ts, tp, margin, feasible, title) -> bytes:
    """Margin to the nearer tension limit over the workspace; hatched where infeasible."""
    fig = _figure(figsize=(6.4, 5.4))
    ax = fig.subplots(subplot_kw={"projection": "polar"})
    T, Z = _closed(ts, margin)
    _, F = _closed(ts, feasible.astype(float))
    R = np.degrees(tp)
    lim = _absmax(Z)
    mesh = ax.pcolormesh(T, R, Z, cmap="RdYlGn", vmin=-lim, vmax=lim, shading="nearest")
    if (F < 0.5).any():
        ax.contourf(T, R, F, levels=[-0.5, 0.5], colors="none", hatches=["xx"])
    fig.colorbar(mesh, ax=ax, pad=0.1, label="margin to the nearer tension limit [N]")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("θs (angle) / θp [deg] (radius)")
    return _png(fig)


def cable_surfaces(ts, tp, tensions, lengths, title) -> bytes:
    """Per-cable length and tension maps over (θs, θp): the paper's Fig. 6 (one row per cable)."""
    n = tensions.shape[2]
    fig = _figure(figsize=(10, 3 * n))
    axes = fig.subplots(n, 2, sharex=True, sharey=True, squeeze=False)
    for i in range(n):
        for col, (data, label, cmap) in enumerate(((lengths[:, :, i] * 1e3, f"l{i + 1} [mm]", "viridis"),
                                                    (tensions[:, :, i], f"T{i + 1} [N]", "magma"))):
            ax = axes[i, col]
            m = ax.pcolormesh(np.degrees(ts), np.degrees(tp), data, shading="nearest", cmap=cmap)
            fig.colorbar(m, ax=ax, label=label)
            ax.set_ylabel("θp [deg]")
    for ax in axes[-1]:
        ax.set_xlabel("θs [deg]")
    fig.suptitle(title)
    return _png(fig)


def cable_curves(ts, tensions, lengths, theta_p, title) -> bytes:
    """Lengths and tensions against θs at one bend: the paper's Fig. 7 (one curve per cable)."""
    fig = _figure(figsize=(11, 4))
    a1, a2 = fig.subplots(1, 2)
    for i in range(tensions.shape[1]):
        a1.plot(np.degrees(ts), lengths[:, i] * 1e3, label=f"cable {i + 1}")
        a2.plot(np.degrees(ts), tensions[:, i], label=f"cable {i + 1}")
    a1.set(xlabel="θs [deg]", ylabel="length [mm]", title=f"cable lengths, θp = {math.degrees(theta_p):.1f}°")
    a2.set(xlabel="θs [deg]", ylabel="tension [N]", title=f"cable tensions, θp = {math.degrees(theta_p):.1f}°")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return _png(fig)


def parasitic_maps(ts, tp, s_perp, twist, title) -> bytes:
    """|s_perp| and |twist| over the workspace (polar maps, θs as angle, θp as radius): the
    out-of-plane motion of SPEC 5 that Assumption 1 sets to zero."""
    fig = _figure(figsize=(11, 4.8))
    R = np.degrees(tp)
    for n, (data, label) in enumerate(((np.abs(s_perp) * 1e3, "|s_perp| [mm]"),
                                       (np.degrees(np.abs(twist)), "|twist| [deg]"))):
        ax = fig.add_subplot(1, 2, n + 1, projection="polar")
        T, Z = _closed(ts, data)
        mesh = ax.pcolormesh(T, R, Z, cmap="viridis", vmin=0.0, vmax=_absmax(Z), shading="nearest")
        fig.colorbar(mesh, ax=ax, pad=0.1, label=label)
        ax.set_title(label.split()[0], fontsize=10)
        ax.set_xlabel("θs (angle) / θp [deg] (radius)")
    fig.suptitle(title)
    return _png(fig)


def sum_max_maps(ts, tp, tensions, title) -> bytes:
    """T_sum and T_max over (θs, θp): the paper's Fig. 8."""
    fig = _figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    for ax, data, label in ((axes[0], tensions.sum(axis=2), "T_sum [N]"),
                            (axes[1], tensions.max(axis=2), "T_max [N]")):
        m = ax.pcolormesh(np.degrees(ts), np.degrees(tp), data, shading="nearest", cmap="magma")
        fig.colorbar(m, ax=ax, label=label)
        ax.set(xlabel="θs [deg]", ylabel="θp [deg]", title=label.split()[0])
    fig.suptitle(title)
    return _png(fig)


def objective_surface(A, B, G, optimum, title, label) -> bytes:
    """g(a, b) over the design box with the optimum marked: the paper's Figs. 9-10."""
    fig = _figure(figsize=(6, 5))
    ax = fig.subplots()
    m = ax.contourf(A * 1e3, B * 1e3, G, levels=30, cmap="viridis")
    ax.contour(A * 1e3, B * 1e3, G, levels=12, colors="k", linewidths=0.4, alpha=0.5)
    fig.colorbar(m, ax=ax, label=label)
    ax.plot(optimum[0] * 1e3, optimum[1] * 1e3, "r*", ms=14, label="optimum")
    ax.set(xlabel="base radius a [mm]", ylabel="platform radius b [mm]", title=title)
    ax.legend()
    return _png(fig)


def error_maps(ts, tp, E, per_tp) -> bytes:
    """The linear model's relative error against the elastica: s0, F1, M vs theta_p, and each
    tension over the workspace (polar maps, %)."""
    fig = _figure(figsize=(13, 7.5))
    ax = fig.add_subplot(2, 3, 1)
    R = np.degrees(tp)
    for key, style in (("s0", "-"), ("F1", "--"), ("M", "-.")):
        ax.plot(R, 100 * np.asarray(per_tp[key]), style, label=key)
    ax.set_xlabel("θp [deg]")
    ax.set_ylabel("(linear − elastica) / elastica [%]")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title("in-plane loads", fontsize=10)
    lim = _absmax(100 * E)
    for i in range(4):
        pax = fig.add_subplot(2, 3, 2 + i + (i >= 2), projection="polar")
        T, Z = _closed(ts, 100 * E[:, :, i])
        mesh = pax.pcolormesh(T, R, Z, cmap="coolwarm", vmin=-lim, vmax=lim, shading="nearest")
        pax.set_title(f"T{i + 1} error [%]", fontsize=10)
        pax.set_yticklabels([])
    fig.colorbar(mesh, ax=fig.axes, shrink=0.6, label="(linear − elastica) / elastica [%]")
    return _png(fig)

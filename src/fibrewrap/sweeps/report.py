"""``sweep.html``: one self-contained page with a sweep's bands, sensitivities and failures.

Per fibre, the band of its force and its length over the samples (median, 5 to 95 %)
against the motion coordinate (the step, or a body's translation along a world axis,
design ``[report] coordinate``); the sensitivity of each fibre's final-step force to
every sampled value (Spearman's rank correlation, and scatter plots of the strongest);
the samples that are not ok with their reasons.  Drawn from the tables in memory.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import rankdata  # noqa: E402

from ..results import store  # noqa: E402

BAND = (5.0, 50.0, 95.0)
"""The band's percentiles: low edge, median, high edge."""
MAX_SCATTER = 6
"""Scatter plots per fibre: the sampled values its final force depends on most."""
SCATTER_COLUMNS = 3
"""Scatter plots in a row."""
MAX_FAILURES = 100
"""Samples listed in the failures table."""
COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def coordinate(scene, design) -> tuple[np.ndarray, str]:
    """(steps,) the motion coordinate of every step and its label.

    The step number, or with ``[report] coordinate = { body, axis }`` the body frame's
    world translation along the axis from its position at step 0 (scene unit).
    """
    steps = np.arange(scene.motion.n_steps)
    if design.coordinate is None:
        return steps.astype(float), "step"
    b, axis = design.coordinate
    x = np.array([scene.body_pose(s, b)[axis, 3] for s in steps])
    name = scene.bodies[b].name
    return x - x[0], f"{name} translation along {'xyz'[axis]} ({scene.units})"


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of the finite pairs (NaN below 3 pairs or for a constant)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return float("nan")
    rx, ry = rankdata(x[ok]), rankdata(y[ok])
    rx, ry = rx - rx.mean(), ry - ry.mean()
    den = np.sqrt(np.sum(rx * rx) * np.sum(ry * ry))
    return float(np.sum(rx * ry) / den) if den > 0 else float("nan")


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def band(fibres, fibre: str, column: str, n_steps: int) -> np.ndarray:
    """(3, steps) the 5 %, median and 95 % of ``column`` of a fibre over the samples, per step.

    Only converged steps count; a step with none is NaN.
    """
    rows = fibres[(fibres["fibre"] == fibre) & fibres["converged"].astype(bool)]
    out = np.full((3, n_steps), np.nan)
    for s, values in rows.groupby("step")[column]:
        v = values.to_numpy(float)
        v = v[np.isfinite(v)]
        if len(v) and 0 <= int(s) < n_steps:
            out[:, int(s)] = np.percentile(v, BAND)
    return out


def _bands_figure(fibres, names, x, xlabel, units) -> str:
    """Force and length bands, a column per fibre."""
    n = len(names)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n + 0.5, 6.0), squeeze=False)
    for j, name in enumerate(names):
        for i, (column, label) in enumerate(
            (("max_force", "max force (N)"), ("length", f"length ({units})"))
        ):
            ax = axes[i, j]
            lo, mid, hi = band(fibres, name, column, len(x))
            ax.fill_between(x, lo, hi, color=COLOURS[j % len(COLOURS)], alpha=0.3,
                            label="5-95 %")  # fmt: skip
            ax.plot(x, mid, color=COLOURS[j % len(COLOURS)], label="median")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(name)
                ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def final_forces(fibres, samples, names, last_step: int) -> dict[str, np.ndarray]:
    """{fibre: (samples,) its max force at the last step}, NaN where it did not converge."""
    out = {}
    index = samples["sample"].to_numpy()
    rows = fibres[(fibres["step"] == last_step) & fibres["converged"].astype(bool)]
    for name in names:
        r = rows[rows["fibre"] == name]
        f = np.full(len(index), np.nan)
        f[np.searchsorted(index, r["sample"].to_numpy())] = r["max_force"].to_numpy(float)
        out[name] = f
    return out


def _sensitivity(samples, forces, columns) -> tuple[str, dict]:
    """The table of rank correlations (fibres x sampled values) and the values."""
    rho = {
        name: {c: rank_correlation(samples[c].to_numpy(float), f) for c in columns}
        for name, f in forces.items()
    }
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    rows = []
    for name, values in rho.items():
        cells = "".join(
            f'<td style="background: {_shade(v)}">{"-" if np.isnan(v) else f"{v:+.2f}"}</td>'
            for v in values.values()
        )
        rows.append(f"<tr><th>{html.escape(name)}</th>{cells}</tr>")
    return f"<table><tr><th>fibre</th>{head}</tr>{''.join(rows)}</table>", rho


def _shade(v: float) -> str:
    """A cell colour: red for a positive correlation, blue for a negative, white for none."""
    if not np.isfinite(v):
        return "#fff"
    a = min(abs(v), 1.0)
    r, g, b = (255, int(255 * (1 - a)), int(255 * (1 - a))) if v > 0 else (
        int(255 * (1 - a)), int(255 * (1 - a)), 255)  # fmt: skip
    return f"rgb({r}, {g}, {b})"


def _scatter_figure(samples, force, rho: dict, name: str) -> str:
    """Final force against the sampled values it correlates with most (rows of three)."""
    ranked = sorted((c for c in rho if np.isfinite(rho[c])), key=lambda c: -abs(rho[c]))
    ranked = ranked[:MAX_SCATTER] or list(rho)[:MAX_SCATTER]
    cols = min(len(ranked), SCATTER_COLUMNS)
    rows = -(-len(ranked) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 0.5, 2.8 * rows), squeeze=False)
    for ax in axes.flat[len(ranked) :]:
        ax.set_visible(False)
    for ax, c in zip(axes.flat, ranked, strict=False):
        ax.scatter(samples[c].to_numpy(float), force, s=10, alpha=0.7)
        ax.set_xlabel(c, fontsize=8)
        ax.set_title(f"rho = {rho[c]:+.2f}" if np.isfinite(rho[c]) else "rho: -", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("final max force (N)", fontsize=8)
    fig.suptitle(name)
    fig.tight_layout()
    return _png(fig)


def _table(rows: list[tuple]) -> str:
    return "<table>" + "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r) + "</tr>" for r in rows
    ) + "</table>"  # fmt: skip


def _parameters(design, samples) -> str:
    """A row per sampled value: its path, distribution and spread over the samples."""
    rows = [("column", "distribution", "apply", "min", "median", "max")]
    for p in design.parameters:
        if p.distribution == "normal":
            dist = f"normal, mean {_nums(p.mean)}, sd {_nums(p.sd)}"
        elif p.distribution == "uniform":
            dist = f"uniform, {_nums(p.low)} to {_nums(p.high)}"
        else:
            dist = f"grid of {len(p.values)} values"
        for c in p.columns:
            v = samples[c].to_numpy(float)
            rows.append((c, dist, p.apply, f"{v.min():.6g}", f"{np.median(v):.6g}",
                         f"{v.max():.6g}"))  # fmt: skip
    return _table(rows)


def _nums(a) -> str:
    a = np.atleast_1d(a)
    return (
        f"{a[0]:g}"
        if len(a) == 1 or np.all(a == a[0])
        else "[" + ", ".join(f"{v:g}" for v in a) + "]"
    )


def write_sweep_report(path: Path, scene, design, samples, fibres, counts: dict, ran: dict) -> Path:
    """Write ``sweep.html`` (beside, then renamed).

    Parameters
    ----------
    path : Path
    scene : Scene
        The sweep's scene (its motion gives the coordinate).
    design : Design
    samples, fibres : DataFrame
        The sweep's tables (:mod:`fibrewrap.sweeps.tables`).
    counts : dict of str to int
        Samples by status.
    ran : dict
        ``time_s``, ``workers``, ``dashboard``, ``solved`` of this run.
    """
    names = [f.name for f in scene.fibres]
    x, xlabel = coordinate(scene, design)
    forces = final_forces(fibres, samples, names, scene.motion.n_steps - 1)
    table, rho = _sensitivity(samples, forces, design.columns)
    scatters = "".join(_img(_scatter_figure(samples, forces[n], rho[n], n), n) for n in names)
    bad = samples[samples["status"] != "ok"].head(MAX_FAILURES)
    failures = (
        _table(
            [("sample", "status", "reason")]
            + [(int(r.sample), r.status, r.reason) for r in bad.itertuples()]
        )
        if len(bad)
        else "none"
    )
    summary = _table([
        ("scene", str(scene.path)), ("design", str(design.path)),
        ("method", f"{design.method}, seed {design.seed}, {design.samples} samples"),
        ("samples", ", ".join(f"{n} {s}" for s, n in counts.items() if n)),
        ("this run", f"{len(ran['solved'])} samples solved in {ran['time_s']:.1f} s on "
                     f"{ran['workers']} workers"),
        ("units", f"lengths in {scene.units}, forces in N"),
    ])  # fmt: skip
    title = f"fibrewrap sweep: {scene.path.stem}"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin-bottom: 1em; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
img {{ max-width: 100%; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
{summary}
<h2>Sampled values</h2>{_parameters(design, samples)}
<h2>Bands over the samples (median, 5-95 %)</h2>
{_img(_bands_figure(fibres, names, x, xlabel, scene.units), "bands")}
<h2>Sensitivity of the final-step force (Spearman's rank correlation)</h2>
{table}
{scatters}
<h2>Samples that are not ok</h2>
{failures}
</body></html>
"""
    return store.atomic_write_text(Path(path), page)

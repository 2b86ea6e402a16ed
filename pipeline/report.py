"""Reproduction report: the paper's conclusions tested over seeds.

``python -m pipeline report DIR... [--out DIR]`` collects the job results under ``DIR...``
(see :func:`pipeline.tables.collect_results`), removes duplicate jobs (same
``config_hash``), and writes ``report.md`` with the modelling assumptions read from the
jobs' configs, Tables II/III beside the paper's, a claims table (one-sided Mann-Whitney U
tests over seeds, Holm-corrected within a claim), the disturbance study, and the list of
every input used with its package version and config hash. ``claims.csv``,
``comparisons.csv``, ``disturbance.csv`` and the embedded PNG figures are written beside it.

The output is deterministic: rows are sorted, floats have fixed formats, no timestamps,
PNGs carry no date metadata; every file is written atomically.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from pipeline import tables
from pipeline.figures import _color, _finish_panel, _label, _panels, _save
from pipeline.io import atomic_write_text

__all__ = ["ALPHA", "MIN_SEEDS", "REL_RANGE_THRESHOLD", "build_report", "main"]

#: Significance level of every test.
ALPHA = 0.05
#: Fewest seeds per cell a claim is called on.
MIN_SEEDS = 5
#: Claim 2 ("barely changes"): relative range of medians below this counts as barely.
REL_RANGE_THRESHOLD = 0.10
#: Budget of the disturbance study (the paper's choice).
DISTURBANCE_BUDGET = (15, 30)
#: Claim 6: the budget the paper's Table III names for MSMC-PSOGSA.
TABLE3_BUDGET = (15, 30)

HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"
CLAIM_COLUMNS = ["claim", "statement", "test", "n", "statistic", "p_value", "effect_size", "verdict", "detail"]
COMPARISON_COLUMNS = ["claim", "comparison", "metric", "n_x", "n_y", "median_x", "median_y", "U",
                      "p_raw", "p_holm", "p_raw_reverse", "p_holm_reverse", "effect_size"]
INPUT_COLUMNS = ["job_dir", "controller", "algo", "variant", "particles", "iterations", "disturbance",
                 "seed", "best_sse", "version", "config_hash", "used_in"]

STATEMENTS = {
    1: "MSMC reaches a lower SSE than CSMC for every algorithm and budget of Table II",
    2: "MSMC-PSO's SSE barely changes with the budget",
    3: "MSMC-GSA is the worst of the three MSMC combinations",
    4: "MSMC-PSOGSA improves from (5, 10) to (15, 30) and (25, 50) and is the best MSMC "
       "combination at those budgets",
    5: "PSO-GSA's tuned MSMC chatters less than PSO's",
    6: "The lowest MSMC-PSOGSA SSE of the grid is at 15 particles and 30 iterations (Table III)",
    7: "The MSMC's advantage over the CSMC grows with the mismatched load",
}


# ----------------------------------------------------------------------------------------
# Formatting
# ----------------------------------------------------------------------------------------
def _f4(x: Any) -> str:
    return tables._fmt(x)


def _g(x: Any) -> str:
    """p-values, statistics and effect sizes: 4 significant digits, '-' when absent."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{float(x):.4g}"


def _b(budget: tuple[int, int]) -> str:
    return f"({budget[0]}, {budget[1]})"


def _name(c: str, a: str) -> str:
    return tables._label(c, a).replace(" ", "-")


# ----------------------------------------------------------------------------------------
# Data selection
# ----------------------------------------------------------------------------------------
def deduplicate(results: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Keep one row per ``config_hash`` (ok rows first, then by ``job_dir``); return (kept, dropped).

    Rows without a config hash are all kept.
    """
    order = results.assign(_bad=(results["status"] != "ok").astype(int))
    order = order.sort_values(["_bad", "job_dir"], kind="stable")
    has = order["config_hash"].notna()
    dup = has & order.duplicated("config_hash", keep="first")
    kept = order[~dup].drop(columns="_bad")
    dropped = order[dup].drop(columns="_bad")
    kept = kept.sort_values(tables.SORT_COLUMNS, kind="stable", na_position="last", ignore_index=True)
    return kept, dropped.sort_values("job_dir", kind="stable", ignore_index=True)


def _cell(sel: pd.DataFrame, c: str, a: str, budget: tuple[int, int], column: str = "best_sse") -> np.ndarray:
    m = ((sel["controller"] == c) & (sel["algo"] == a) & (sel["particles"] == budget[0])
         & (sel["iterations"] == budget[1]))
    v = sel.loc[m, column].to_numpy(dtype=float)
    return np.sort(v[np.isfinite(v)])


def _budgets(sel: pd.DataFrame, c: str | None = None, a: str | None = None) -> list[tuple[int, int]]:
    s = sel
    if c is not None:
        s = s[(s["controller"] == c) & (s["algo"] == a)]
    return sorted({(int(p), int(i)) for p, i in zip(s["particles"], s["iterations"], strict=True)})


# ----------------------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------------------
def holm(p: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (monotone, capped at 1), NaNs left as NaN."""
    p = [float(x) for x in p]
    idx = [i for i, x in enumerate(p) if not math.isnan(x)]
    m = len(idx)
    out = [math.nan] * len(p)
    running = 0.0
    for rank, i in enumerate(sorted(idx, key=lambda i: (p[i], i))):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def compare_less(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """One-sided Mann-Whitney U of "x is lower than y" (and the reverse), with effect size.

    ``U`` is scipy's statistic of the first sample ``x``; the effect size is the
    rank-biserial correlation ``r = 1 - 2U/(n_x n_y)`` = P(x < y) - P(x > y): +1 when every
    x is below every y (supports "x < y"), -1 when every x is above every y.
    """
    less = stats.mannwhitneyu(x, y, alternative="less")
    greater = stats.mannwhitneyu(x, y, alternative="greater")
    u = float(less.statistic)
    return {"U": u, "p_raw": float(less.pvalue), "p_raw_reverse": float(greater.pvalue),
            "effect_size": 1.0 - 2.0 * u / (len(x) * len(y))}


def _directional_verdict(rows: Sequence[dict[str, Any]], n_min: int) -> str:
    """Verdict of one-sided tests with Holm-adjusted p-values both ways (``p_holm``: as
    claimed, ``p_holm_reverse``: the other way); ``n_min`` is the fewest seeds in any cell."""
    if n_min < MIN_SEEDS:
        return f"inconclusive (n < {MIN_SEEDS})"
    if any(r["p_holm_reverse"] < ALPHA for r in rows):
        return FAILS
    if all(r["p_holm"] < ALPHA for r in rows):
        return HOLDS
    return INCONCLUSIVE


def _n_text(ns: Sequence[int]) -> str:
    return "-" if not ns else (f"{min(ns)}" if min(ns) == max(ns) else f"{min(ns)}-{max(ns)}")


def _claim(number: int, test: str, ns: Sequence[int], statistic: str, p: float, effect: str,
           verdict: str, detail: str) -> dict[str, Any]:
    return {"claim": number, "statement": STATEMENTS[number], "test": test, "n": _n_text(ns),
            "statistic": statistic, "p_value": p, "effect_size": effect, "verdict": verdict,
            "detail": detail}


def _pairwise_claim(number: int, sel: pd.DataFrame, pairs: list[tuple[str, tuple, tuple]],
                    column: str = "best_sse", metric: str = "SSE") -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A claim made of several "x < y" comparisons; ``pairs`` = (label, x cell, y cell).

    Cells are (controller, algo, budget). Holds when every Holm-adjusted one-sided p < ALPHA,
    does not hold when any comparison is significant the other way (Holm-adjusted), else
    inconclusive; missing cells -> missing, fewer than MIN_SEEDS seeds -> inconclusive.
    """
    test = "Mann-Whitney U, one-sided (scipy.stats.mannwhitneyu)" + (", Holm" if len(pairs) > 1 else "")
    samples = [(lab, _cell(sel, *cx, column=column), _cell(sel, *cy, column=column), cx, cy)
               for lab, cx, cy in pairs]
    ns = sorted({len(v) for _, x, y, *_ in samples for v in (x, y)})
    missing = [f"{_name(c[0], c[1])} {_b(c[2])}" for c in sorted(
        {c for _, x, y, cx, cy in samples for v, c in ((x, cx), (y, cy)) if len(v) == 0})]
    if missing:
        return _claim(number, test, [n for n in ns if n], "-", math.nan, "-",
                      f"missing (no data for {', '.join(missing)})", f"{metric}; cells needed: "
                      + "; ".join(lab for lab, *_ in samples)), []
    rows = []
    for lab, x, y, _, _ in samples:
        rows.append({"claim": number, "comparison": lab, "metric": metric, "n_x": len(x), "n_y": len(y),
                     "median_x": float(np.median(x)), "median_y": float(np.median(y)),
                     **compare_less(x, y)})
    for key in ("p_raw", "p_raw_reverse"):
        adj = holm([r[key] for r in rows])
        for r, a in zip(rows, adj, strict=True):
            r[key.replace("raw", "holm")] = a
    stat = f"U {_g(min(r['U'] for r in rows))}" + (
        f"..{_g(max(r['U'] for r in rows))}" if len(rows) > 1 else "")
    effect = f"r {_g(min(r['effect_size'] for r in rows))}" + (
        f"..{_g(max(r['effect_size'] for r in rows))}" if len(rows) > 1 else "")
    p_max = max(r["p_holm"] for r in rows)
    verdict = _directional_verdict(rows, min(ns))
    against = [r["comparison"] for r in rows if r["p_holm_reverse"] < ALPHA]
    n_sig = sum(r["p_holm"] < ALPHA for r in rows)
    detail = f"{metric}; {n_sig}/{len(rows)} comparisons significant as claimed"
    if against:
        detail += "; significant the other way: " + ", ".join(against)
    reversed_ = [r["comparison"] for r in rows if r["median_x"] > r["median_y"]]
    if reversed_:
        detail += f"; median order reversed in {len(reversed_)}/{len(rows)}"
    return _claim(number, test, ns, stat, p_max, effect, verdict, detail), rows


def claim2(sel: pd.DataFrame) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    test = "Kruskal-Wallis H (scipy.stats.kruskal) + relative range of medians"
    cells = {b: _cell(sel, "msmc", "pso", b) for b in tables.PAPER_BUDGETS}
    ns = sorted({len(v) for v in cells.values()})
    missing = [f"MSMC-PSO {_b(b)}" for b, v in cells.items() if len(v) == 0]
    if missing:
        return _claim(2, test, [n for n in ns if n], "-", math.nan, "-",
                      f"missing (no data for {', '.join(missing)})", "SSE over the Table II budgets"), []
    med = [float(np.median(v)) for v in cells.values()]
    rel = (max(med) - min(med)) / min(med) if min(med) > 0 else math.inf
    try:
        kw = stats.kruskal(*cells.values())
        h, p = float(kw.statistic), float(kw.pvalue)
    except ValueError:  # all values identical
        h, p = math.nan, 1.0
    if min(ns) < MIN_SEEDS:
        verdict = f"inconclusive (n < {MIN_SEEDS})"
    elif rel < REL_RANGE_THRESHOLD and not p < ALPHA:
        verdict = HOLDS
    elif p < ALPHA and rel >= REL_RANGE_THRESHOLD:
        verdict = FAILS
    else:
        verdict = INCONCLUSIVE
    detail = ("medians " + ", ".join(f"{_b(b)} {_f4(m)}" for b, m in zip(cells, med, strict=True))
              + f"; threshold: relative range < {REL_RANGE_THRESHOLD:.0%} and KW not significant")
    return _claim(2, test, ns, f"H {_g(h)}", p, f"relative range {_g(rel)}", verdict, detail), []


def claim6(sel: pd.DataFrame) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    test = "Mann-Whitney U, one-sided (scipy.stats.mannwhitneyu)"
    budgets = _budgets(sel, "msmc", "psogsa")
    if TABLE3_BUDGET not in budgets:
        return _claim(6, test, [], "-", math.nan, "-",
                      f"missing (no data for MSMC-PSOGSA {_b(TABLE3_BUDGET)})",
                      f"budgets present: {', '.join(map(_b, budgets)) or 'none'}"), []
    cells = {b: _cell(sel, "msmc", "psogsa", b) for b in budgets}
    ns = sorted({len(v) for v in cells.values()})
    if len(budgets) < 2:
        return _claim(6, test, ns, "-", math.nan, "-", "missing (no data for a second budget)",
                      f"only {_b(TABLE3_BUDGET)} present"), []
    ranked = sorted(budgets, key=lambda b: (float(np.median(cells[b])), b[0] * b[1], b[0]))
    best = ranked[0]
    if best == TABLE3_BUDGET:
        other = ranked[1]
        x, y, lab = cells[TABLE3_BUDGET], cells[other], f"{_b(TABLE3_BUDGET)} < runner-up {_b(other)}"
    else:
        other = best
        x, y, lab = cells[best], cells[TABLE3_BUDGET], f"lowest-median {_b(best)} < {_b(TABLE3_BUDGET)}"
    r = {"claim": 6, "comparison": f"MSMC-PSOGSA {lab}", "metric": "SSE", "n_x": len(x), "n_y": len(y),
         "median_x": float(np.median(x)), "median_y": float(np.median(y)), **compare_less(x, y)}
    r["p_holm"], r["p_holm_reverse"] = r["p_raw"], r["p_raw_reverse"]
    if min(ns) < MIN_SEEDS:
        verdict = f"inconclusive (n < {MIN_SEEDS})"
    elif best == TABLE3_BUDGET and r["p_raw"] < ALPHA:
        verdict = HOLDS
    elif best != TABLE3_BUDGET and r["p_raw"] < ALPHA:
        verdict = FAILS
    else:
        verdict = INCONCLUSIVE
    detail = (f"lowest median at {_b(best)} of {len(budgets)} budgets; test: {lab}"
              + ("" if best == TABLE3_BUDGET else " (a significant result refutes the claim)"))
    return _claim(6, test, ns, f"U {_g(r['U'])}", r["p_raw"], f"r {_g(r['effect_size'])}", verdict,
                  detail), [r]


def claims(sel: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Claims 1-6 on the paper slice ``sel``: (claims table, per-comparison table)."""
    B = tables.PAPER_BUDGETS
    out = []
    out.append(_pairwise_claim(1, sel, [
        (f"{tables.DISPLAY[a]} {_b(b)}: MSMC < CSMC", ("msmc", a, b), ("csmc", a, b))
        for a in tables.ALGOS for b in B]))
    out.append(claim2(sel))
    out.append(_pairwise_claim(3, sel, [
        (f"MSMC {_b(b)}: {tables.DISPLAY[a]} < GSA", ("msmc", a, b), ("msmc", "gsa", b))
        for b in B for a in ("pso", "psogsa")]))
    pairs4 = [(f"MSMC-PSOGSA {_b(b)} < {_b(B[0])}", ("msmc", "psogsa", b), ("msmc", "psogsa", B[0]))
              for b in B[1:]]
    pairs4 += [(f"MSMC {_b(b)}: PSOGSA < {tables.DISPLAY[a]}", ("msmc", "psogsa", b), ("msmc", a, b))
               for b in B[1:] for a in ("pso", "gsa")]
    out.append(_pairwise_claim(4, sel, pairs4))
    out.append(_pairwise_claim(5, sel, [
        (f"MSMC {_b(b)}: PSOGSA < PSO (chattering)", ("msmc", "psogsa", b), ("msmc", "pso", b))
        for b in B], column="metric_chattering", metric="chattering index [V/s]"))
    out.append(claim6(sel))
    claim_rows = [c for c, _ in out]
    comp_rows = [r for _, rs in out for r in rs]
    return (pd.DataFrame(claim_rows, columns=CLAIM_COLUMNS),
            pd.DataFrame(comp_rows, columns=COMPARISON_COLUMNS))


# ----------------------------------------------------------------------------------------
# Disturbance study
# ----------------------------------------------------------------------------------------
def disturbance_slice(ok: pd.DataFrame, variant: str | None) -> tuple[pd.DataFrame, tuple[int, int] | None, str]:
    """Jobs of the disturbance study: every disturbance at one budget, and why that budget."""
    sel = ok if variant is None else ok[ok["variant"] == variant]
    if sel.empty:
        return sel, None, "no successful jobs"
    counts = {b: sel[(sel["particles"] == b[0]) & (sel["iterations"] == b[1])]["disturbance"].nunique()
              for b in _budgets(sel)}
    if counts.get(DISTURBANCE_BUDGET, 0) > 0:
        budget, why = DISTURBANCE_BUDGET, "the paper's budget"
    else:
        budget = min(counts, key=lambda b: (-counts[b], b[0] * b[1], b[0]))
        why = f"the budget with most disturbance values ({_b(DISTURBANCE_BUDGET)} absent)"
    part = sel[(sel["particles"] == budget[0]) & (sel["iterations"] == budget[1])]
    return part, budget, why


def disturbance_summary(part: pd.DataFrame) -> pd.DataFrame:
    """SSE over seeds per controller x algorithm x disturbance: n, median, Q1, Q3, min, max."""
    rows = []
    for (c, a, d), g in part.groupby(["controller", "algo", "disturbance"], sort=True):
        v = g["best_sse"].to_numpy(float)
        q1, q3 = np.percentile(v, [25, 75])
        rows.append({"controller": c, "algo": a, "disturbance": float(d), "n": len(v),
                     "median": float(np.median(v)), "q1": float(q1), "q3": float(q3),
                     "min": float(v.min()), "max": float(v.max())})
    return pd.DataFrame(rows, columns=["controller", "algo", "disturbance", "n", "median", "q1", "q3", "min", "max"])


def advantage_trend(part: pd.DataFrame) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Claim 7: per algorithm, Spearman's rho of the per-(disturbance, seed) advantage
    CSMC SSE - MSMC SSE (seeds paired) against the disturbance, one-sided (grows), Holm over
    algorithms. Holds if significant for every algorithm, does not hold if any is
    significantly decreasing; needs >= 2 disturbances and >= MIN_SEEDS pairs each."""
    test = "Spearman rho, one-sided (scipy.stats.spearmanr), Holm over algorithms"
    algos = [a for a in tables.ALGOS if a in set(part["algo"])] + sorted(set(part["algo"]) - set(tables.ALGOS))
    per: list[dict[str, Any]] = []
    missing: list[str] = []
    for a in algos:
        # one job per (controller, disturbance, seed): the first by job_dir if several remain
        g = part[part["algo"] == a].sort_values("job_dir", kind="stable").drop_duplicates(
            ["controller", "disturbance", "seed"], keep="first")
        m = g[g["controller"] == "msmc"].set_index(["disturbance", "seed"])["best_sse"]
        c = g[g["controller"] == "csmc"].set_index(["disturbance", "seed"])["best_sse"]
        both = sorted(set(m.index) & set(c.index))
        if not both:
            missing.append(f"paired MSMC/CSMC {tables.DISPLAY.get(a, a)}")
            continue
        d = np.array([k[0] for k in both], float)
        adv = np.array([c[k] - m[k] for k in both], float)
        n_per = [int((d == v).sum()) for v in sorted(set(d))]
        row = {"algo": a, "n_disturbances": len(n_per), "n_pairs_min": min(n_per), "n_pairs_max": max(n_per),
               "rho": math.nan, "p_raw": math.nan, "p_raw_reverse": math.nan,
               "median_advantage": {float(v): float(np.median(adv[d == v])) for v in sorted(set(d))}}
        if len(n_per) >= 2 and np.ptp(adv) > 0:
            up = stats.spearmanr(d, adv, alternative="greater")
            down = stats.spearmanr(d, adv, alternative="less")
            row.update(rho=float(up.statistic), p_raw=float(up.pvalue), p_raw_reverse=float(down.pvalue))
        per.append(row)
    if not per or (len(set(part["controller"])) < 2):
        return _claim(7, test, [], "-", math.nan, "-",
                      "missing (no data for " + (", ".join(missing) or "MSMC and CSMC jobs") + ")", ""), per
    for key in ("p_raw", "p_raw_reverse"):
        for r, adj in zip(per, holm([r[key] for r in per]), strict=True):
            r[key.replace("raw", "holm")] = adj
    ns = sorted({n for r in per for n in (r["n_pairs_min"], r["n_pairs_max"])})
    few_d = [r["algo"] for r in per if r["n_disturbances"] < 2]
    if missing or few_d:
        what = missing + ([f"a second disturbance value at budget {_b(_budget_of(part))}"] if few_d else [])
        verdict = f"missing (no data for {', '.join(what)})"
    else:
        verdict = _directional_verdict(per, min(ns))
    rhos = [r["rho"] for r in per if not math.isnan(r["rho"])]
    ps = [r["p_holm"] for r in per if not math.isnan(r["p_holm"])]
    detail = "; ".join(f"{tables.DISPLAY.get(r['algo'], r['algo'])}: rho {_g(r['rho'])}, p(Holm) "
                       f"{_g(r.get('p_holm', math.nan))}" for r in per)
    stat = "-" if not rhos else f"rho {_g(min(rhos))}" + (f"..{_g(max(rhos))}" if len(rhos) > 1 else "")
    return _claim(7, test, ns, stat, max(ps) if ps else math.nan, stat,
                  verdict, "advantage = CSMC SSE - MSMC SSE per (disturbance, seed); " + detail), per


def _budget_of(part: pd.DataFrame) -> tuple[int, int]:
    return (int(part["particles"].iloc[0]), int(part["iterations"].iloc[0]))


def disturbance_figure(summary: pd.DataFrame, budget: tuple[int, int], title: str) -> Figure:
    """Median SSE vs disturbance per controller x algorithm: IQR band, min-max bars, log y."""
    ctrls = [c for c in tables.CONTROLLERS if c in set(summary["controller"])] + sorted(
        set(summary["controller"]) - set(tables.CONTROLLERS))
    fig, axes = _panels(max(len(ctrls), 1), sharey=True)
    for ax, c in zip(axes, ctrls, strict=False):
        s = summary[summary["controller"] == c]
        for a in sorted(set(s["algo"]), key=lambda a: (tables.ALGOS.index(a) if a in tables.ALGOS else 99, a)):
            g = s[s["algo"] == a].sort_values("disturbance")
            d, med = g["disturbance"].to_numpy(float), g["median"].to_numpy(float)
            ax.errorbar(d, med, yerr=[med - g["min"].to_numpy(float), g["max"].to_numpy(float) - med],
                        color=_color(a), marker="o", capsize=3, label=_label(a))
            ax.fill_between(d, g["q1"].to_numpy(float), g["q3"].to_numpy(float), color=_color(a), alpha=0.2, lw=0)
        if (s["min"] > 0).all():
            ax.set_yscale("log")
        _finish_panel(ax, _label(c), "load disturbance [N]")
    axes[0].set_ylabel("median SSE [cm$^2$] (band: IQR, bars: min-max)")
    fig.suptitle(f"{title} at budget {_b(budget)}")
    return fig


def boxplot_figure(sel: pd.DataFrame, title: str) -> Figure:
    """SSE over seeds per Table II cell (box plots), one panel per budget, log y."""
    budgets = [b for b in tables.PAPER_BUDGETS if b in _budgets(sel)] or _budgets(sel)
    fig, axes = _panels(max(len(budgets), 1), width=5.0)
    groups = [(c, a) for c in tables.CONTROLLERS for a in tables.ALGOS]
    for ax, b in zip(axes, budgets, strict=False):
        data, labels, colors = [], [], []
        for c, a in groups:
            v = _cell(sel, c, a, b)
            if len(v):
                data.append(v)
                labels.append(f"{tables.DISPLAY[c]}\n{tables.DISPLAY[a]}")
                colors.append(_color(a))
        if data:
            bp = ax.boxplot(data, tick_labels=labels, patch_artist=True)
            for patch, col in zip(bp["boxes"], colors, strict=True):
                patch.set_facecolor(col)
                patch.set_alpha(0.5)
            if all((v > 0).all() for v in data):
                ax.set_yscale("log")
        ax.set_title(f"budget {_b(b)}")
        ax.tick_params(axis="x", labelsize="small")
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].set_ylabel("SSE [cm$^2$] over seeds")
    fig.suptitle(title)
    return fig


# ----------------------------------------------------------------------------------------
# Modelling assumptions from the configs
# ----------------------------------------------------------------------------------------
def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k in sorted(obj):
            out |= _flatten(obj[k], f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: obj}


_PER_JOB_KEYS = {"seed", "particles", "iterations", "disturbance"}


def assumptions(used: pd.DataFrame) -> tuple[list[tuple[str, str, list[str]]], list[str]]:
    """Distinct config values over the used jobs: [(section, key, values)], and problems."""
    seen: dict[tuple[str, str], set[str]] = {}
    problems = []
    for job_dir in sorted(set(used["job_dir"])):
        try:
            data = json.loads((Path(job_dir) / "result.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            problems.append(f"{job_dir}: {exc}")
            continue
        cfg = data.get("config")
        if not isinstance(cfg, dict):
            problems.append(f"{job_dir}: result.json has no config")
            continue
        cfg = dict(cfg)
        ctrl = cfg.pop("controller", {}) or {}
        algo = cfg.pop("algo", {}) or {}
        flat: list[tuple[str, str, Any]] = []
        for k, v in _flatten(cfg).items():
            if k in _PER_JOB_KEYS:
                continue
            section = k.split(".")[0] if "." in k else "scenario"
            flat.append((section, k, v))
        cname = ctrl.get("name", "?") if isinstance(ctrl, dict) else "?"
        for k, v in _flatten(ctrl).items():
            if k != "name":
                flat.append((f"controller {cname}", f"controller.{k}", v))
        aname = algo.get("name", "?") if isinstance(algo, dict) else "?"
        for k, v in _flatten(algo).items():
            if k != "name":
                flat.append((f"algorithm {aname}", f"algo.{k}", v))
        for k, v in _flatten(data.get("options") or {}).items():
            flat.append((f"algorithm {aname}", f"resolved options.{k}", v))
        for section, k, v in flat:
            seen.setdefault((section, k), set()).add(json.dumps(v, sort_keys=True))
    order = {"plant": 0, "reference": 1, "scenario": 2, "solver": 3}
    rows = sorted(seen, key=lambda sk: (order.get(sk[0], 4), sk[0], sk[1]))
    return [(s, k, sorted(seen[(s, k)])) for s, k in rows], problems


# ----------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------
def _md(header: list[str], rows: list[list[str]]) -> str:
    return tables._md_table(header, rows)


def _claims_md(cl: pd.DataFrame) -> str:
    header = ["claim", "statement", "test", "n (seeds per cell)", "statistic", "p-value", "effect size",
              "verdict", "detail"]
    rows = [[str(r.claim), r.statement, r.test, r.n, r.statistic, _g(r.p_value), r.effect_size,
             f"**{r.verdict}**", r.detail] for r in cl.itertuples(index=False)]
    return _md(header, rows)


def _comparisons_md(cp: pd.DataFrame) -> str:
    header = ["claim", "comparison (x < y)", "metric", "n x", "n y", "median x", "median y", "U",
              "p", "p Holm", "p reverse", "p reverse Holm", "effect r"]
    rows = [[str(r.claim), r.comparison, r.metric, str(r.n_x), str(r.n_y), _f4(r.median_x), _f4(r.median_y),
             _g(r.U), _g(r.p_raw), _g(r.p_holm), _g(r.p_raw_reverse), _g(r.p_holm_reverse), _g(r.effect_size)]
            for r in cp.itertuples(index=False)]
    return _md(header, rows) if rows else "No comparisons could be computed.\n"


def _csv(df: pd.DataFrame) -> str:
    return tables._csv_text(df)


def _seed_summary(sel: pd.DataFrame) -> str:
    if sel.empty:
        return "no cells"
    n = sel.groupby(["controller", "algo", "particles", "iterations", "disturbance"]).size()
    dist = n.value_counts().sort_index()
    return (f"{len(n)} cells, seeds per cell {int(n.min())}-{int(n.max())} ("
            + ", ".join(f"{int(k)} seeds: {int(v)} cells" for k, v in dist.items()) + ")")


def build_report(results: pd.DataFrame, out_dir: str | Path) -> dict[str, Path]:
    """Write report.md, claims.csv, comparisons.csv, disturbance.csv, inputs.csv and the
    figures into ``out_dir`` from collected results; return file name -> path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    kept, dropped = deduplicate(results)
    ok = tables.successful(kept)
    bad = tables.failed_jobs(kept)

    sel, meta = tables.select_slice(kept, tables.PAPER_DISTURBANCE, None)
    variant = meta["variant"]
    cl, cp = claims(sel)
    part, dbudget, dwhy = disturbance_slice(ok, variant)
    dsum = disturbance_summary(part)
    c7, trend = advantage_trend(part)
    cl = pd.concat([cl, pd.DataFrame([c7], columns=CLAIM_COLUMNS)], ignore_index=True)

    used_claims = set(sel["job_dir"])
    used_dist = set(part["job_dir"])
    inputs = ok.copy()
    inputs["used_in"] = [
        "+".join(x for x, u in (("claims", j in used_claims), ("disturbance", j in used_dist)) if u) or "-"
        for j in inputs["job_dir"]]
    inputs = inputs[INPUT_COLUMNS].sort_values("job_dir", kind="stable", ignore_index=True)
    used = inputs[inputs["used_in"] != "-"]

    figs: list[tuple[str, str]] = []
    if not dsum.empty:
        paths["disturbance.png"] = _save(disturbance_figure(dsum, dbudget, "SSE vs load disturbance"),
                                         out / "disturbance.png")
        figs.append(("SSE vs load disturbance", "disturbance.png"))
    if not sel.empty:
        paths["table2_boxplots.png"] = _save(boxplot_figure(sel, "SSE over seeds per Table II cell"),
                                             out / "table2_boxplots.png")

    versions = sorted({str(v) for v in used["version"]})
    L: list[str] = ["# Reproduction report: the paper's claims tested over seeds", ""]
    L += [f"- Package versions of the results used: {', '.join(versions) or 'none'}",
          f"- Jobs found: {len(results)} ({int((results['status'] == 'ok').sum())} ok, "
          f"{int((results['status'] == 'failed').sum())} failed, {int((results['status'] == 'invalid').sum())} invalid); "
          f"{len(dropped)} duplicate(s) (same config_hash) counted once; {len(used)} results used",
          f"- Claims 1-6 slice: disturbance {tables.PAPER_DISTURBANCE:g} N, variant {variant}: {_seed_summary(sel)}",
          "- Disturbance study: " + ("no data" if dbudget is None else
                                     f"budget {_b(dbudget)} ({dwhy}), variant {variant}: {_seed_summary(part)}"),
          "- The report is generated deterministically from the inputs listed below (no timestamps).", ""]

    L += ["## Method", "",
          f"- A *cell* is (controller, algorithm, particles, iterations, disturbance); its sample is "
          f"the best SSE [cm^2] (or the chattering index) of each seed. Claims 1-6 use the jobs at the "
          f"paper's disturbance {tables.PAPER_DISTURBANCE:g} N and the variant \"paper\" when present "
          f"(else the most common); here: {variant}.",
          "- Jobs found in several folders (same config_hash) are counted once (the first by job_dir, ok first).",
          f"- alpha = {ALPHA}. A claim needing a cell with fewer than {MIN_SEEDS} seeds is "
          f"\"inconclusive (n < {MIN_SEEDS})\"; a claim needing an absent cell is \"missing (no data for ...)\".",
          "- Pairwise claims (1, 3, 4, 5): one-sided Mann-Whitney U tests (`scipy.stats.mannwhitneyu`, "
          "default method) of \"x < y\" over seeds, Holm-corrected within the claim; both directions are "
          "tested. Holds if every Holm-adjusted p < alpha; does not hold if any comparison is significant "
          "the other way (Holm-adjusted); else inconclusive. The p-value column shows the largest "
          "Holm-adjusted p in the claimed direction. U is scipy's statistic of x; effect size "
          "r = 1 - 2U/(n_x n_y) = P(x < y) - P(x > y) (rank-biserial; +1: every x below every y, supports the claim).",
          f"- With {MIN_SEEDS} seeds per cell the smallest one-sided exact Mann-Whitney p is 1/252 = 0.00397, so a "
          "claim of up to 12 Holm-corrected comparisons can still reach significance.",
          "- Tables II/III are `pipeline.tables.table2/table3` at the paper's disturbance (median [IQR; best; n] "
          "over seeds beside the published SSE).",
          "- Claim 1: per algorithm and Table II budget, MSMC < CSMC (9 comparisons).",
          f"- Claim 2: relative range (max - min)/min of the MSMC-PSO median SSEs over the three Table II "
          f"budgets (effect size) and a Kruskal-Wallis test (`scipy.stats.kruskal`). Holds if the range < "
          f"{REL_RANGE_THRESHOLD:.0%} and KW p >= alpha; does not hold if KW p < alpha and range >= "
          f"{REL_RANGE_THRESHOLD:.0%}; else inconclusive.",
          "- Claim 3: per Table II budget, MSMC PSO < GSA and PSOGSA < GSA (6 comparisons).",
          "- Claim 4: MSMC-PSOGSA (15, 30) < (5, 10) and (25, 50) < (5, 10); at (15, 30) and (25, 50) "
          "PSOGSA < PSO and PSOGSA < GSA (6 comparisons).",
          "- Claim 5: chattering index of the best gains (total variation of u per second, V/s, "
          "`metrics.chattering`), MSMC PSOGSA < PSO per Table II budget (3 comparisons).",
          f"- Claim 6: among all budgets present for MSMC-PSOGSA, the one with the lowest median SSE "
          f"(ties: fewer evaluations). If it is {_b(TABLE3_BUDGET)}: holds if {_b(TABLE3_BUDGET)} is "
          f"significantly lower than the runner-up, else inconclusive. Otherwise: does not hold if the "
          f"lowest-median budget is significantly lower than {_b(TABLE3_BUDGET)}, else inconclusive. "
          f"Every budget's cell needs >= {MIN_SEEDS} seeds.",
          f"- Claim 7 (disturbance study): jobs at budget {_b(DISTURBANCE_BUDGET)} (else the budget with most "
          "disturbance values) at every disturbance present. Per algorithm, the advantage is CSMC SSE - "
          "MSMC SSE for each (disturbance, seed) where both controllers have that seed; Spearman's rho "
          "of the advantage vs the disturbance, one-sided (\"grows\": `scipy.stats.spearmanr(..., "
          "alternative='greater')`, and 'less' for the reverse), Holm over the algorithms. Holds if every "
          "algorithm's trend is significantly increasing; does not hold if any is significantly "
          "decreasing; else inconclusive. Needs >= 2 disturbances and >= 5 seed pairs per disturbance.",
          ""]

    L += ["## Modelling assumptions in force", "",
          "Read from the `config` of every result used; a key with several values lists them all.", ""]
    rows_a, problems = assumptions(used)
    L.append(_md(["section", "key", "value(s)"], [[s, k, "; ".join(v)] for s, k, v in rows_a])
             if rows_a else "No configs found in the results used.\n")
    if problems:
        L += ["", "Configs that could not be read:", ""] + [f"- {p}" for p in problems]
    L.append("")

    L += ["## Tables II and III (ours beside the paper's)", ""]
    t2 = tables.table2(kept, tables.PAPER_DISTURBANCE)
    t3 = tables.table3(kept, tables.PAPER_DISTURBANCE)
    L += [tables.grid_markdown(t2) if len(t2) else "Table II: no data at the paper's disturbance.\n", "",
          tables.table3_markdown(t3), ""]
    if "table2_boxplots.png" in paths:
        L += ["![SSE over seeds per Table II cell](table2_boxplots.png)", ""]

    L += ["## Claims", "", f"Verdicts at alpha = {ALPHA}; n is the number of seeds per cell (min-max) "
          "over the cells a claim needs. Also in `claims.csv`.", "", _claims_md(cl), "",
          "### Comparisons", "", "Every pairwise test behind the claims (also in `comparisons.csv`).", "",
          _comparisons_md(cp), ""]

    L += ["## Disturbance study", ""]
    if dsum.empty:
        L += ["No data.", ""]
    else:
        L += [f"Budget {_b(dbudget)} ({dwhy}); variant {variant}; SSE [cm^2] over seeds. Also in `disturbance.csv`.", "",
              _md(["controller", "algorithm", "disturbance [N]", "n", "median", "Q1", "Q3", "min", "max"],
                  [[tables.DISPLAY.get(r.controller, r.controller), tables.DISPLAY.get(r.algo, r.algo),
                    f"{r.disturbance:g}", str(r.n), _f4(r.median), _f4(r.q1), _f4(r.q3), _f4(r.min), _f4(r.max)]
                   for r in dsum.itertuples(index=False)]), ""]
        for title, name in figs:
            L += [f"![{title}]({name})", ""]
        if trend:
            L += ["MSMC advantage (median over seeds of CSMC SSE - MSMC SSE, paired by seed) and its trend:", "",
                  _md(["algorithm", "median advantage per disturbance", "rho", "p (grows)", "p Holm",
                       "p (shrinks) Holm"],
                      [[tables.DISPLAY.get(r["algo"], r["algo"]),
                        ", ".join(f"{d:g} N: {_f4(v)}" for d, v in r["median_advantage"].items()),
                        _g(r["rho"]), _g(r["p_raw"]), _g(r.get("p_holm", math.nan)),
                        _g(r.get("p_holm_reverse", math.nan))] for r in trend]), ""]
        L += [f"Does the MSMC's advantage grow with the mismatched load, as the paper argues? "
              f"**{c7['verdict']}** ({c7['detail']}).", ""]

    L += ["## Inputs", "", f"Every successful result found ({len(inputs)}); `used_in` says which part of the "
          "report used it. Also in `inputs.csv`.", "",
          _md(["job_dir", "controller", "algo", "variant", "particles", "iterations", "disturbance", "seed",
               "best_sse", "version", "config_hash", "used_in"],
              [[str(r.job_dir), str(r.controller), str(r.algo), str(r.variant), str(r.particles), str(r.iterations),
                f"{r.disturbance:g}", str(r.seed), _f4(r.best_sse), str(r.version), str(r.config_hash), r.used_in]
               for r in inputs.itertuples(index=False)]), ""]
    if len(dropped):
        L += ["Duplicates counted once (same config_hash as a listed job):", "",
              _md(["job_dir", "config_hash"], [[str(r.job_dir), str(r.config_hash)]
                                              for r in dropped.itertuples(index=False)]), ""]
    if len(bad):
        L += ["## Failed or invalid jobs", "", "Excluded from all statistics:", "",
              _md(["job_dir", "status", "error"], [[str(r.job_dir), str(r.status), str(r.error)]
                                                   for r in bad.itertuples(index=False)]), ""]

    paths["report.md"] = out / "report.md"
    atomic_write_text(paths["report.md"], "\n".join(L).rstrip("\n") + "\n")
    for name, df in (("claims.csv", cl), ("comparisons.csv", cp), ("disturbance.csv", dsum),
                     ("inputs.csv", inputs)):
        paths[name] = out / name
        atomic_write_text(paths[name], _csv(df))
    return paths


def main(dirs: Sequence[str | Path], out_dir: str | Path = "outputs/report") -> int:
    """``python -m pipeline report DIR... [--out DIR]``.

    Returns
    -------
    int
        0 on success, 1 when some jobs failed or were invalid (the report is still written and
        lists them), 2 when a folder is missing or holds no ``result.json``.
    """
    results = tables.load_or_report(dirs)
    if results is None:
        return 2
    n_bad = tables.report_bad_jobs(results)
    paths = build_report(results, out_dir)
    print("wrote:")
    for name in sorted(paths):
        print(f"  {paths[name]}")
    return 1 if n_bad else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main([Path(a) for a in sys.argv[1:]]))

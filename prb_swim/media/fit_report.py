"""The fit report (``prb-swim fit ... --report FIT.html``): one self-contained HTML file per fit.

Sections (each a ``<section id=...>``): ``summary`` (kind, cost, RMSE, evaluations, interval method),
``warnings`` (identifiability: parameters on bounds, wide intervals, strong correlations, weakly
constrained ones), ``data`` (the command's own figure of the data with the fit and residuals),
``residuals`` (the residuals in order and their autocorrelation, with the +-2/sqrt(T) band of
independent residuals), ``parameters`` (value, unit, bounds, 95 % interval, interval method, flags),
``correlation`` (matrix and heat map), ``starts`` (every start with its initial point, end and
cost), ``provenance`` (package and MuJoCo versions, data and spec hashes, command, date) and
``video`` (an H.264 MP4 embedded when one is given, else a note).

Everything is inline: figures are PNGs (drawn with :mod:`prb_swim.media.figures`) in base64
``data:`` URIs, the style sheet is in the page, there are no scripts and nothing is fetched, so the
file can be mailed or archived alone. mujoco.sysid's report, the peer, loads plotly from the web.
"""
from __future__ import annotations

import base64
import html
import math
import os

import numpy as np

from prb_swim.core.errors import InputError
from prb_swim.core.io import atomic_write_text, pending, scratch_dir
from prb_swim.core.records import FitRecord
from prb_swim.fitting.fitter import FitResult
from prb_swim.media.figures import plt, save_figure

__all__ = ["write_fit_report", "fit_report_html", "SECTIONS", "MAX_EMBED_VIDEO_BYTES"]

SECTIONS = ("summary", "warnings", "data", "residuals", "parameters", "correlation", "starts", "provenance",
            "video")
MAX_EMBED_VIDEO_BYTES = 40 * 2 ** 20     # larger videos are linked, not embedded

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:1em 2em;color:#222}
h1{font-size:1.5em;border-bottom:2px solid #357;padding-bottom:.3em}
h2{font-size:1.15em;color:#357;margin-top:1.6em}
table{border-collapse:collapse;font-size:.88em;margin:.5em 0}
th,td{border:1px solid #ccd;padding:3px 7px;text-align:right}
th{background:#eef2f7}
td.l,th.l{text-align:left}
.warn{background:#fff4e0;border-left:4px solid #e69500;padding:.4em .8em;margin:.3em 0}
.ok{background:#eaf7ea;border-left:4px solid #3a3;padding:.4em .8em}
.flag{display:inline-block;background:#fde2e2;color:#900;border-radius:3px;padding:0 4px;margin:1px;
font-size:.85em}
img{max-width:100%;border:1px solid #ddd}
code{background:#f4f4f4;padding:1px 3px}
nav a{margin-right:.8em}
"""


def _esc(x) -> str:
    return html.escape(str(x))


def _num(x, fmt: str = ".5g") -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, str):
        return _esc(x)
    try:
        f = float(x)
    except (TypeError, ValueError):
        return _esc(x)
    if math.isnan(f):
        return "NaN"
    if math.isinf(f):
        return "&infin;" if f > 0 else "&minus;&infin;"
    return format(f, fmt)


def _png_uri(path: str) -> str:
    with open(path, "rb") as fh:
        return "data:image/png;base64," + base64.b64encode(fh.read()).decode("ascii")


def _figure_uri(fig) -> str:
    """A matplotlib figure as a PNG data URI (written through :func:`save_figure`)."""
    with scratch_dir(prefix="prb_report_") as tmp:
        path = os.path.join(tmp, "fig.png")
        save_figure(fig, path)
        return _png_uri(path)


def _img(uri: str, alt: str) -> str:
    return f'<img src="{uri}" alt="{_esc(alt)}">'


def _residual_figure(res: FitResult) -> str:
    """Residuals in order (by sample when the fit had a time index) and their autocorrelation."""
    r = np.asarray(res.residuals, float)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.2), constrained_layout=True)
    if res.time_index is not None:
        idx = np.asarray(res.time_index)
        first = np.r_[True, np.diff(idx) < 0]          # a new component starts where the index falls back
        comp = np.cumsum(first) - 1
        for c in np.unique(comp):
            sel = comp == c
            ax[0].plot(idx[sel], r[sel], ".-", ms=3, lw=0.6, label=f"component {c}")
        ax[0].set_xlabel("sample (frame)")
        ax[0].legend(fontsize=7)
    else:
        ax[0].plot(np.arange(r.size), r, ".-", ms=3, lw=0.6, color="k")
        ax[0].set_xlabel("residual element")
    ax[0].axhline(0.0, color="0.5", lw=0.8)
    ax[0].set_ylabel("residual (model - data)")
    ax[0].set_title(f"residuals: RMS {res.rmse:.3g}", fontsize=9)
    acf = res.interval_info.get("acf") if res.interval_info else None
    if acf is None:
        x = r - r.mean()
        L = min(40, max(1, r.size // 2))
        den = float(x @ x) or 1.0
        acf = [float(x[:x.size - k] @ x[k:]) / den for k in range(L + 1)]
    acf = np.asarray(acf, float)
    T = res.interval_info.get("samples", r.size) if res.interval_info else r.size
    ax[1].bar(np.arange(acf.size), acf, width=0.6, color="tab:blue")
    band = 2.0 / math.sqrt(max(T, 1))
    ax[1].axhspan(-band, band, color="tab:orange", alpha=0.2, label="+-2/sqrt(T): independent")
    ax[1].axhline(0.0, color="0.5", lw=0.8)
    ax[1].set_xlabel("lag [samples]")
    ax[1].set_ylabel("autocorrelation")
    bw = res.interval_info.get("bandwidth_samples") if res.interval_info else None
    ax[1].set_title("residual autocorrelation" + (f" (window bandwidth {bw})" if bw is not None else ""),
                    fontsize=9)
    ax[1].legend(fontsize=7)
    return _figure_uri(fig)


def _correlation_figure(names, M) -> str:
    M = np.asarray(M, float)
    n = len(names)
    fig, ax = plt.subplots(figsize=(1.2 + 0.75 * n, 1.0 + 0.65 * n), constrained_layout=True)
    im = ax.imshow(np.nan_to_num(M), vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(n), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    for i in range(n):
        for j in range(n):
            ax.text(j, i, "" if not np.isfinite(M[i, j]) else f"{M[i, j]:+.2f}", ha="center", va="center",
                    fontsize=7, color="w" if np.isfinite(M[i, j]) and abs(M[i, j]) > 0.6 else "k")
    fig.colorbar(im, ax=ax, shrink=0.8)
    return _figure_uri(fig)


def _table(head, rows, left=(0,)) -> str:
    th = "".join(f'<th class="{"l" if i in left else ""}">{h}</th>' for i, h in enumerate(head))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i in left else ""}">{c}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _video_html(video) -> str:
    if not video:
        return "<p>No video was given for this fit (<code>--video</code> embeds the tracked or side-by-side " \
               "H.264 MP4).</p>"
    path = os.fspath(video)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such video for the report")
    size = os.path.getsize(path)
    ext = os.path.splitext(path)[1].lower()
    mime = {".mp4": "video/mp4", ".m4v": "video/mp4", ".webm": "video/webm"}.get(ext, "video/mp4")
    if size <= MAX_EMBED_VIDEO_BYTES:
        with open(path, "rb") as fh:
            data = base64.b64encode(fh.read()).decode("ascii")
        src = f"data:{mime};base64,{data}"
        note = f"embedded ({size / 2 ** 20:.1f} MiB)"
    else:
        src = html.escape(os.path.abspath(path))
        note = f"linked, not embedded ({size / 2 ** 20:.0f} MiB &gt; {MAX_EMBED_VIDEO_BYTES // 2 ** 20} MiB)"
    return (f'<video controls loop muted playsinline style="max-width:100%"><source src="{src}" type="{mime}">'
            f"</video><p>{_esc(os.path.basename(path))}: {note}. Browsers play H.264 MP4 (what "
            f"<code>prb-swim render</code> writes).</p>")


def fit_report_html(record: FitRecord, result: FitResult | None = None, *, figures=(), video=None,
                    title: str = "") -> str:
    """The report's HTML text.

    Args:
        record: the fit record (parameters, statistics, provenance).
        result: the :class:`~prb_swim.fitting.fitter.FitResult` (residuals, starts); None: the
            sections that need it say so.
        figures: (caption, PNG path) of the command's own figures (the data with the fit).
        video: an MP4 (H.264) to embed (or link when larger than :data:`MAX_EMBED_VIDEO_BYTES`).
    """
    st, prov = record.statistics, record.provenance
    names = list(record.parameters)
    title = title or f"prb_swim fit report: {record.kind}"
    parts = [f"<h1>{_esc(title)}</h1>", "<nav>" + "".join(f'<a href="#{s}">{s}</a>' for s in SECTIONS) + "</nav>"]

    ivinfo = st.get("intervals") or {}
    summ = [("kind", _esc(record.kind)), ("schema", _esc(record.schema)), ("cost (0.5 sum r^2)", _num(st.get("cost"))),
            ("RMSE", _num(st.get("rmse"))), ("data (residual elements)", _esc(st.get("n_data", "&ndash;"))),
            ("residual evaluations", _esc(st.get("nfev", "&ndash;"))), ("solver", _esc(st.get("message", ""))),
            ("interval method", _esc(ivinfo.get("method", "not recorded"))),
            ("effective samples / dof", f"{_num(ivinfo.get('effective_samples'))} / {_num(ivinfo.get('effective_dof'))}"),
            ("residual AR(1) coefficient", _num(ivinfo.get("ar1_coefficient"), ".3f")),
            ("wall time [s]", _num(st.get("wall_time_s"), ".3g"))]
    parts.append('<section id="summary"><h2>Summary</h2>' + _table(["", ""], summ) + "</section>")

    warns = list(st.get("warnings") or [])
    if warns:
        body = "".join(f'<div class="warn">{_esc(w)}</div>' for w in warns)
    else:
        body = '<div class="ok">No identifiability warnings: no parameter on a bound, every interval within ' \
               '&plusmn;50 % and inside half its bounds, no correlation beyond 0.95.</div>'
    parts.append(f'<section id="warnings"><h2>Warnings ({len(warns)})</h2>{body}</section>')

    figs = "".join(f"<figure>{_img(_png_uri(pending(p)), cap)}<figcaption>{_esc(cap)}</figcaption></figure>"
                   for cap, p in figures if p and os.path.isfile(pending(p)))
    parts.append('<section id="data"><h2>Data and fit</h2>' + (figs or "<p>No figure of the data was made.</p>")
                 + "</section>")

    if result is not None:
        parts.append('<section id="residuals"><h2>Residuals and their autocorrelation</h2>'
                     + _img(_residual_figure(result), "residuals") +
                     "<p>Bars outside the band mean correlated residuals (tracking error, model error): the "
                     "intervals then come from the sandwich covariance with this autocorrelation "
                     "(docs/fitting.md).</p></section>")
    else:
        parts.append('<section id="residuals"><h2>Residuals</h2><p>Not available for this fit.</p></section>')

    rows = []
    for n, p in record.parameters.items():
        lo, hi = p.bounds
        ci = "&ndash;" if p.ci95 is None else f"[{_num(p.ci95[0])}, {_num(p.ci95[1])}]"
        rel = ""
        if p.ci95 is not None and p.value != 0:
            rel = f"{50 * (p.ci95[1] - p.ci95[0]) / abs(p.value):.3g} %"
        flags = "".join(f'<span class="flag">{_esc(f)}</span>' for f in p.flags) or "&ndash;"
        rows.append([_esc(n), _num(p.value), _esc(p.unit), f"[{_num(lo)}, {_num(hi)}]", ci, rel, _num(p.stderr),
                     _esc(p.interval or "not recorded"), flags])
    parts.append('<section id="parameters"><h2>Parameters</h2>'
                 + _table(["name", "value", "unit", "bounds", "95 % interval", "&plusmn; (rel.)", "std. error",
                           "interval", "flags"], rows, left=(0, 2, 7, 8)) + "</section>")

    corr = st.get("correlation") or {}
    M = corr.get("matrix")
    cn = corr.get("names") or names
    if M:
        Mf = np.array([[np.nan if x is None else float(x) for x in row] for row in M])
        crow = [[_esc(cn[i])] + [_num(Mf[i, j], "+.3f") for j in range(len(cn))] for i in range(len(cn))]
        parts.append('<section id="correlation"><h2>Correlation matrix</h2>' + _table([""] + [_esc(c) for c in cn], crow)
                     + _img(_correlation_figure(cn, Mf), "correlation matrix") + "</section>")
    else:
        parts.append('<section id="correlation"><h2>Correlation matrix</h2><p>Not recorded.</p></section>')

    srows = []
    if result is not None:
        for i, s in enumerate(result.starts):
            x0 = ", ".join(f"{k}={_num(v, '.4g')}" for k, v in s.x0.items())
            end = ", ".join(f"{k}={_num(v, '.4g')}" for k, v in s.values.items()) if s.values else "&ndash;"
            srows.append([str(i) + (" (best)" if i == result.best_start else ""), x0, end, _num(s.cost, ".6g"),
                          str(s.nfev), _esc(s.failed or s.message)])
        stable = _table(["start", "from", "to", "cost", "nfev", "outcome"], srows, left=(1, 2, 5))
    else:
        costs = st.get("start_costs") or []
        stable = _table(["start", "cost"], [[str(i), _num(c, ".6g")] for i, c in enumerate(costs)])
    parts.append('<section id="starts"><h2>Starts and their costs</h2>' + stable + "</section>")

    prow = [[_esc(k), f"<code>{_esc(v)}</code>"] for k, v in prov.items()]
    parts.append('<section id="provenance"><h2>Provenance</h2>' + _table(["", ""], prow, left=(0, 1)) + "</section>")
    parts.append('<section id="video"><h2>Video</h2>' + _video_html(video) + "</section>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>\n" + "\n".join(parts)
            + "\n</body></html>\n")


def write_fit_report(path, record: FitRecord, result: FitResult | None = None, *, figures=(), video=None,
                     title: str = "") -> None:
    """Write :func:`fit_report_html` to ``path`` atomically."""
    atomic_write_text(os.fspath(path), fit_report_html(record, result, figures=figures, video=video, title=title))

"""The paper reproduction: all four controllers on both cases in paper mode.

Writes into ``out``: ``metrics.json`` (keys ``"A/composite"``, ...), one CSV per
run, ``summary.md`` with the metrics table and the paper's claims as measured,
and PNG figures matching the paper's Figures 3-12.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from cdpr_env.io import write_csv, write_json, write_text
from cdpr_env.simulation import CONTROLLERS, SimResult, simulate

#: Paper mode checks the paper's claims over the first 15 s of each case.
CLAIM_WINDOW_S = 15.0


def run_all(
    cases: Iterable[str] = ("A", "B"),
    duration: float = 20.0,
    progress: Callable[[int, int, str], None] | None = None,
    settings=None,
) -> dict[str, SimResult]:
    jobs = [(c, k) for c in cases for k in CONTROLLERS]
    out = {}
    for i, (case, ctrl) in enumerate(jobs):
        if progress:
            progress(i, len(jobs), f"{case}/{ctrl}")
        out[f"{case}/{ctrl}"] = simulate(case, ctrl, duration=duration, settings=settings)
    if progress:
        progress(len(jobs), len(jobs), "done")
    return out


def _rms(r: SimResult, start: float, stop: float) -> np.ndarray | None:
    m = r.window(start, stop)
    if r.diverged and r.t_end < stop or not m.any():
        return None
    return np.sqrt(np.mean(r.error[m] ** 2, axis=0))


def claims(results: dict[str, SimResult]) -> list[tuple[str, str, bool]]:
    """The paper's section-5 claims, each with what this run measured and whether
    it holds (over the first 15 s, as paper mode fixes)."""
    w = CLAIM_WINDOW_S
    rows: list[tuple[str, str, bool]] = []
    fmt = lambda v: "n/a" if v is None else "[" + ", ".join(f"{x:.2e}" for x in v) + "]"  # noqa: E731
    if "A/adaptive_robust" in results:
        r = results["A/adaptive_robust"]
        rows.append((
            "Fig. 3: Case A adaptive_robust (no fast term) goes unstable",
            f"diverged={r.diverged} at t={r.t_end:.3f} s ({r.reason})",
            r.diverged and r.t_end <= w,
        ))
    if "A/composite" in results:
        r = results["A/composite"]
        rms = _rms(r, 5.0, w)
        early = r.window(0.0, w)
        tmin = float(r.tension[early].min())
        rows.append((
            "Figs. 5-6: Case A composite is stable with errors of order 1e-3..1e-2 after the transient",
            f"diverged={r.diverged}; RMS error 5-15 s (x, y, phi) = {fmt(rms)}",
            (not r.diverged) and rms is not None and bool(np.all(rms < 5e-2)),
        ))
        rows.append((
            "Fig. 8: Case A composite keeps every cable in tension",
            f"min tension over 0-15 s = {tmin:.2f} N",
            tmin > 0.0,
        ))
        rho = r.rho[early]
        peak, end = rho.max(axis=0), rho[-1]
        rose = peak > rho[0] * (1 + 1e-9)
        rows.append((
            "Fig. 7: rho rises while the errors leave the boundary layer, then falls back",
            "rho(0) = " + fmt(rho[0]) + ", peak 0-15 s = " + fmt(peak) + ", rho(15 s) = " + fmt(end)
            + f"; axes that rose: {', '.join(n for n, k in zip(('x', 'y', 'phi'), rose) if k) or 'none'}",
            bool(rose.any() and np.all(end[rose] < peak[rose])),
        ))
    if "A/composite_pid" in results and "A/composite" in results:
        a, p = _rms(results["A/composite"], 5.0, w), _rms(results["A/composite_pid"], 5.0, w)
        rows.append((
            "Fig. 4: composite_pid tracks phi worse than composite in Case A",
            f"RMS phi error 5-15 s: composite_pid {fmt(None if p is None else p[2:])} rad, "
            f"composite {fmt(None if a is None else a[2:])} rad",
            p is None or (a is not None and p[2] > a[2]),
        ))
    if "B/composite" in results:
        r = results["B/composite"]
        rms = _rms(r, 5.0, w)
        rows.append((
            "Figs. 11-12: Case B composite tracks the circle with errors of order 1e-3 m",
            f"diverged={r.diverged}; RMS error 5-15 s (x, y) = {fmt(None if rms is None else rms[:2])} m",
            (not r.diverged) and rms is not None and bool(np.all(rms[:2] < 1e-2)),
        ))
    if "B/adaptive_robust" in results:
        r = results["B/adaptive_robust"]
        rms = _rms(r, 5.0, w)
        rows.append((
            "Fig. 9: Case B adaptive_robust vibrates and tracks poorly",
            f"diverged={r.diverged} at t={r.t_end:.3f} s ({r.reason})" if r.diverged
            else f"RMS error 5-15 s = {fmt(rms)}",
            r.diverged or (rms is not None and bool(np.any(rms[:2] > 1e-2))),
        ))
    if "B/composite_ctc" in results and "B/composite" in results:
        c, a = _rms(results["B/composite_ctc"], 5.0, w), _rms(results["B/composite"], 5.0, w)
        ok = c is None or (a is not None and float(np.linalg.norm(c[:2])) > float(np.linalg.norm(a[:2])))
        rows.append((
            "Fig. 10 vs 11: composite_ctc tracks the Case B circle worse than composite",
            f"RMS XY error 5-15 s: composite_ctc {fmt(None if c is None else c[:2])} m, "
            f"composite {fmt(None if a is None else a[:2])} m",
            ok,
        ))
    return rows


def summary_markdown(results: dict[str, SimResult]) -> str:
    settings = next(iter(results.values())).settings if results else []
    lines = [
        "# Paper reproduction (paper mode)",
        "",
        "All four controllers on both cases, 20 s each, true plant m = 3.0 kg, Iz = 0.04,",
        "Im = 0.7, xA = yA = 2.2 m against the nominal model of Table 1; control at 1 kHz",
        "(zero-order hold); RK4 with its step chosen from the stiffest mode (one 1 ms step",
        "per period at these stiffnesses; within 1e-8 m of paper mode's 0.1 ms stepping, which",
        "`--set sim.dt=1e-4` selects). Errors are `x - x_d` after t = 5 s.",
        "",
        *( [f"Settings: {', '.join(f'{n}={v}' for n, v in settings)}", ""] if settings else []),
        "| run | diverged | t_end (s) | RMS err x, y (mm) | RMS err phi (mrad) | max abs err x, y (mm) | min / max tension (N) | final rho | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, r in results.items():
        m = r.metrics()
        rms, mx = m["rms_error_after_5s"], m["max_abs_error_after_5s"]
        rho = m["final_rho"]
        lines.append(
            f"| {key} | {'yes (' + str(r.reason) + ')' if r.diverged else 'no'} | {r.t_end:.3f} | "
            + (f"{rms[0] * 1e3:.3f}, {rms[1] * 1e3:.3f} | {rms[2] * 1e3:.3f} | "
               f"{mx[0] * 1e3:.3f}, {mx[1] * 1e3:.3f} | " if rms else "n/a | n/a | n/a | ")
            + f"{m['min_tension']:.2f} / {m['max_tension']:.4g} | "
            + (", ".join(f"{v:.3g}" for v in rho) if rho else "n/a")
            + f" | {m['wall_s']:.3f} |"
        )
    lines += ["", "## The paper's claims, as measured (first 15 s, paper mode)", "",
              "| claim | measured | holds |", "|---|---|---|"]
    for claim, measured, ok in claims(results):
        lines.append(f"| {claim} | {measured} | {'yes' if ok else '**no**'} |")
    late = []
    for key in ("A/composite", "B/composite"):
        if key in results and results[key].rho is not None:
            r = results[key]
            r15, r20 = r.rho[r.window(0, CLAIM_WINDOW_S)][-1], r.rho[-1]
            late.append(
                f"- {key}: rho at 15 s = [{', '.join(f'{v:.3g}' for v in r15)}], "
                f"at {r.t_end:.0f} s = [{', '.join(f'{v:.3g}' for v in r20)}]."
            )
    if late:
        lines += ["", "## Beyond 15 s", "",
                  "Law (9) has no leakage: where |S_i| stays above eps_i, rho_i grows",
                  "exponentially. Measured, not retuned:", ""] + late
    return "\n".join(lines) + "\n"


def write_outputs(results: dict[str, SimResult], out: Path) -> list[Path]:
    """Every output file of the paper reproduction (see :func:`publish`)."""
    from cdpr_env import plots

    def build(stage: Path) -> list[str]:
        names = write_run_csvs(stage, results)
        names.append(write_json(stage / "metrics.json",
                                {k: r.metrics() for k, r in results.items()}).name)
        names.append(write_text(stage / "summary.md", summary_markdown(results)).name)
        for name, key, plot in plots.PAPER_FIGURES:
            if key in results:
                names.append(plot(results[key], stage / name).name)
        return names

    return publish(out, build)


def write_run_csvs(stage: Path, runs: dict) -> list[str]:
    """One CSV per run (``"A/composite"`` -> ``A_composite.csv``), from each
    result's ``csv_rows()``; the file names."""
    return [write_csv(stage / f"{key.replace('/', '_')}.csv", *r.csv_rows()).name
            for key, r in runs.items()]


def publish(out: Path, build: Callable[[Path], list[str]]) -> list[Path]:
    """Run ``build(stage)``, which writes files into a staging folder beside
    ``out`` and returns their names, then move them into ``out`` with
    interrupts held off, so that ``out`` never mixes files of two runs (an
    interrupted run leaves the previous one intact)."""
    import os
    import shutil
    import signal
    import tempfile

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.staging-"))
    try:
        names = build(stage)
        main_thread = threading_main()
        if main_thread:
            old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for n in names:
                os.replace(stage / n, out / n)
        finally:
            if main_thread:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return [out / n for n in names]
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def progress_bar(i: int, n: int, label: str, stream=sys.stderr) -> None:
    width = 30
    filled = int(width * i / n) if n else width
    stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {i}/{n} {label:<24}")
    if i >= n:
        stream.write("\n")
    stream.flush()

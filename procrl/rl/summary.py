"""What a finished run tells its user: the summary lines, and how a run that stops by
itself before ``train.total_frames`` says why (in the summary and ``metrics.json``)."""

from __future__ import annotations

from pathlib import Path

from procrl.baselines.reference import RL
from procrl.files import BEST_FILE, COMPARISON_DIR, REPORT_TABLE_FILE, TENSORBOARD_DIR

# metrics["stopped_on"] -> (the train setting that stopped the run, the summary's words)
STOPS = {
    "time_budget": (
        "time_budget_s",
        "on the time budget (train.time_budget_s={:g}) before train.total_frames",
    ),
    "plateau": (
        "plateau_frames",
        "on a plateau: no better validation return in train.plateau_frames={} frames",
    ),
}


def stop_record(stopped_on: str | None, train_settings: object) -> dict:
    """The ``metrics.json`` entries of a run's early stop: why, and the setting's value
    (none for a run that reached its frames)."""
    if stopped_on is None:
        return {}
    setting = STOPS[stopped_on][0]
    return {"stopped_on": stopped_on, setting: getattr(train_settings, setting)}


def summary(metrics: dict) -> str:
    """The few lines a user reads at the end of a run."""
    run_dir = Path(metrics["run_dir"])
    rows = [
        f"procrl: trained {metrics['frames']} frames, {metrics['updates']} updates in "
        f"{metrics['wall_time_s']:.0f} s",
        f"  outputs      {run_dir}",
    ]
    if metrics.get("stopped_on") in STOPS:
        setting, words = STOPS[metrics["stopped_on"]]
        rows.insert(1, f"  stopped      {words.format(metrics[setting])}")
    for label in ("final", "best"):
        m = metrics[label]
        rows.append(
            f"  {label:<12} validation return {m['validation']['return']:.2f}, test return "
            f"{m['test']['return']:.2f} (IAE {m['test']['iae']:.2f}, TV {m['test']['tv']:.1f})"
        )
    if metrics["best"].get("frames") is not None:
        rows.append(
            f"  shipped      {BEST_FILE}: the best validation return, at frame "
            f"{metrics['best']['frames']} of {metrics['frames']}"
        )
    if "comparison" in metrics:
        gaps = metrics["comparison"]
        simc = gaps.get("gap_to_simc_pct", {}).get(RL)
        simc = f", SIMC PI {simc:+.1f} %" if simc is not None else ""
        rows.append(
            f"  best vs      optimum {gaps['gap_to_optimum_pct'][RL]:+.1f} %, "
            f"tuned PI {gaps['gap_to_pi_pct'][RL]:+.1f} %{simc} (return; + is worse, "
            f"see {run_dir / COMPARISON_DIR / REPORT_TABLE_FILE})"
        )
    else:
        rows.append("  best vs      baselines not computed (train.baselines=false)")
    rows += [
        f"  controller   Controller.load({str(run_dir)!r})",
        f"  tensorboard  tensorboard --logdir {run_dir / TENSORBOARD_DIR}",
    ]
    return "\n".join(rows)

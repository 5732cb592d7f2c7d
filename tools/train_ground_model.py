"""Train the shipped ground model (calib/ground_model.npz) on simulator runs and score it
on held-out runs (seeds disjoint from the training seeds). See calib/README.md.

Run: python tools/train_ground_model.py [--scenarios paper field] [--worlds clean hard]
[--out calib/ground_model.npz]
Prints JSON: the training runs, the model size and the held-out scores per scenario and
world.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sgnav.io.ground_data import run_pairs
from sgnav.io.ground_model import save_model
from sgnav.plan.classifier import SvmConfig, train_classifier
from sgnav.plan.ground_eval import score, training_set
from sgnav.plan.segmentation import FeatureConfig

TRAIN_SEEDS = (100, 101, 102, 103)
EVAL_SEEDS = (200, 201)
CALIB = Path(__file__).resolve().parent.parent / "calib"


def ensure_run(runs_dir: Path, scenario: str, seed: int, world: str = "clean") -> Path:
    """The run log of ``scenario`` at ``seed`` in ``world`` (clean, hard) under
    ``runs_dir``, simulated if missing."""
    from sgnav.sim.run import run_scripted
    from sgnav.sim.scenario import load_scenario

    out = runs_dir / (f"{scenario}_{seed}" if world == "clean" else f"{scenario}_{world}_{seed}")
    if not (out / "events.jsonl").is_file():
        run_scripted(load_scenario(scenario), out, seed=seed, overwrite=True, world=world)
    return out


def train(runs: list[Path], every: int, features: FeatureConfig, svm: SvmConfig):  # type: ignore[no-untyped-def]
    pairs = (p for run in runs for p in run_pairs(run, every=every))
    X, y = training_set(pairs, features)
    info = {"train_runs": [r.name for r in runs], "every": every,
            "label_rule": "ground if >= 50% of the block is free floor"}
    return train_classifier(X, y, features, svm, info=info)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenarios", nargs="+", default=["paper", "field"])
    # the shipped model is the clean world's; with hard as well it lost navigation runs
    # (docs/experiments/2026-12-navigation-measurements.md)
    ap.add_argument("--worlds", nargs="+", default=["clean"], choices=["clean", "hard"])
    ap.add_argument("--train-seeds", nargs="+", type=int, default=list(TRAIN_SEEDS))
    ap.add_argument("--eval-seeds", nargs="+", type=int, default=list(EVAL_SEEDS))
    ap.add_argument("--runs-dir", type=Path, default=Path("out/ground_training"))
    ap.add_argument("--out", type=Path, default=CALIB / "ground_model.npz")
    ap.add_argument("--every", type=int, default=2, help="every N-th frame for training")
    args = ap.parse_args()
    if set(args.train_seeds) & set(args.eval_seeds):
        raise SystemExit("training and evaluation seeds must be disjoint")

    train_runs = [ensure_run(args.runs_dir, s, seed, w) for w in args.worlds
                  for s in args.scenarios for seed in args.train_seeds]
    model = train(train_runs, args.every, FeatureConfig(), SvmConfig())
    held_out: dict[str, dict[str, float | int]] = {}
    for w in args.worlds:
        for s in args.scenarios:
            runs = [ensure_run(args.runs_dir, s, seed, w) for seed in args.eval_seeds]
            pairs = (p for run in runs for p in run_pairs(run))
            held_out[s if w == "clean" else f"{s} ({w})"] = score(model, pairs).report()
    model.info["eval_seeds"] = list(args.eval_seeds)
    model.info["held_out"] = held_out
    save_model(args.out, model)
    print(json.dumps({"model": str(args.out), "bytes": args.out.stat().st_size,
                      "support_vectors": int(model.support_vectors.shape[0]),
                      "train_runs": [r.name for r in train_runs], "held_out": held_out},
                     indent=2))


if __name__ == "__main__":
    main()

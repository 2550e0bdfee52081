"""Sweep λ1 of AutoTaskSal's loss (eq. 5, λ2 = 1) and report pixels kept vs driving error.

    python benchmarks/lambda_sweep.py --data DS [--net2 RUN] --epochs 4 --out notes.txt

Trains a Model1 (Net2) first unless --net2 is given, then one Net1 per λ1 with the same
seed. For each it reports, on the validation episodes, the fraction of (non-HUD) pixels with
attention > 0.5, LOSS2 (frozen Net2's action MSE on frame × attention), and LOSS2 relative
to Net2's MSE on raw frames. The default λ1 (gazedrive.train.defaults.DEFAULT_LAMBDA1) is the
largest λ1 that keeps LOSS2 within 1.25× of the raw-frame MSE: the fewest pixels the driver
can do without at almost no cost in accuracy.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit

LAMBDAS = (0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.3)
TOLERANCE = 1.25


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", required=True)
    ap.add_argument("--net2", help="trained Model1 run (default: train one here)")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--driver-epochs", type=int, default=8)
    ap.add_argument("--lambdas", type=float, nargs="+", default=LAMBDAS)
    ap.add_argument("--out")
    args = ap.parse_args()
    lines = ["# AutoTaskSal λ1 sweep (λ2 = 1)", f"command: {' '.join(sys.argv)}"]
    with tempfile.TemporaryDirectory() as tmp:
        net2 = args.net2
        if not net2:
            net2 = str(Path(tmp) / "model1")
            rows = fit(
                resolve_config("driver", args.data, epochs=args.driver_epochs), net2, progress=False
            )
            lines.append(
                f"Model1 (Net2): val MSE {min(r['val_loss'] for r in rows):.5f} after {args.driver_epochs} epochs"
            )
        lines.append(f"{'lambda1':>8} {'kept':>6} {'loss1':>7} {'loss2':>8} {'loss2/raw':>9}")
        print("\n".join(lines), flush=True)
        results = []
        for lam in args.lambdas:
            config = resolve_config(
                "autotasksal", args.data, net2=net2, lambda1=lam, epochs=args.epochs
            )
            last = fit(config, Path(tmp) / f"net1_{lam}", progress=False)[-1]
            ratio = last["val_loss2"] / last["net2_raw_mse"]
            results.append((lam, last["val_kept"], ratio))
            line = f"{lam:8.3f} {last['val_kept']:6.3f} {last['val_loss1']:7.3f} {last['val_loss2']:8.5f} {ratio:9.2f}"
            print(line, flush=True)
            lines.append(line)
    ok = [lam for lam, _, ratio in results if ratio <= TOLERANCE]
    lines.append(f"largest λ1 with LOSS2 ≤ {TOLERANCE}× raw-frame MSE: {max(ok) if ok else 'none'}")
    print(lines[-1])
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

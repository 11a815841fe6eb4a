"""Diagnostic of identify's posterior σ on one benchmark case (issue 9): draws from the posterior itself.

Usage::

    python benchmarks/sigma_draws.py [--speed 1.2] [--seed 12] [--length 40] [--draws 300]

Builds the case as ``benchmarks/identify.py`` does (``cases.CaseSpec``: S-bend, ERRI ×2 over 0.1–20 m, ±5 %
mismatch, biases), runs ``identify`` and keeps its last factorization (through a wrapper of the estimator's
``_result``, an internal: this is a diagnostic, not an API). From the banded factor L (LLᵀ = the band block
of the normal matrix) it draws δ = L⁻ᵀz, z ~ N(0, I): posterior errors of a perfectly calibrated model (the
biases, in the border, are left out; they move σ by < 1 %). It prints:

- per wavelength band, the RMS of the drawn errors (σ of that band) against the RMS of the actual error;
- the distribution over the draws of the fraction of samples within ±2σ (σ the CLI's), and how often it
  falls inside 90–99.5 %: what a 40 m run's coverage can be expected to do when σ is exact.

Figures are in benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.cases import CaseSpec, build_case  # noqa: E402

BANDS = ((0.05, 2.5), (2.5, 7.0), (7.0, 20.0), (20.0, 1e4))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=1.2)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--length", type=float, default=40.0)
    ap.add_argument("--draws", type=int, default=300)
    args = ap.parse_args(argv)

    from auscultador.identification import band_pass, estimator
    from auscultador.identification.prior import CHANNELS

    case = build_case(CaseSpec(speed=args.speed, seed=args.seed, length=args.length), tempfile.mkdtemp())
    kept: dict = {}
    result = estimator.Identifier._result

    def keep(self, state, basis, layout, system, *a, **k):
        kept.update(basis=basis, layout=layout, system=system)
        return result(self, state, basis, layout, system, *a, **k)

    estimator.Identifier._result = keep
    try:
        est = estimator.identify(case.measurements_csv, case.track_dir, case.start, vehicle=case.nominal_vehicle)
    finally:
        estimator.Identifier._result = result
    truth = case.truth.at(est.s)
    # posterior draws through the solver's own factor (banded or frontal: both give N(0, H⁻¹))
    draws, _ = kept["system"].sample(np.random.default_rng(0), args.draws)
    s = est.s
    keep_s = (s > s[0] + 0.5) & (s < s[-1] - 0.3)
    print(f"case v{args.speed:g} seed {args.seed}, {args.length:g} m; {args.draws} posterior draws (mm)")
    # every draw's four irregularities on the output grid, once: (len(s), 4, draws)
    X_all = np.stack([kept["basis"].evaluate(kept["layout"].split(draws[:, k], np.zeros(0))[1], s)
                      for k in range(args.draws)], axis=2)
    for c, name in enumerate(CHANNELS):
        X = X_all[:, c, :]
        err = est.irregularities[:, c] - truth[:, c]
        cov = np.mean(np.abs(X[keep_s]) <= 2 * est.sigma[keep_s, c][:, None], axis=0)
        inside = np.mean((cov >= 0.90) & (cov <= 0.995))
        actual = np.mean(np.abs(err[keep_s]) <= 2 * est.sigma[keep_s, c])
        print(f"{name}: σ {np.sqrt(np.mean(est.sigma[keep_s, c] ** 2)) * 1e3:.4f}, error "
              f"{np.sqrt(np.mean(err[keep_s] ** 2)) * 1e3:.4f}; ±2σ of the draws: 5/25/50/75/95 % = "
              + "/".join(f"{v:.1f}" for v in np.percentile(cov * 100, [5, 25, 50, 75, 95]))
              + f", inside 90–99.5 % in {inside * 100:.0f} % of draws (the actual error: {actual * 100:.1f} %)")
        if name in ("alignment", "vertical"):
            parts = []
            for lo, hi in BANDS:
                xb = band_pass(s, X[:, :min(args.draws, 150)], (lo, hi))
                eb = band_pass(s, err, (lo, hi))
                parts.append(f"{lo:g}–{hi:g} m σ {np.sqrt(np.mean(xb[keep_s] ** 2)) * 1e3:.3f} / error "
                             f"{np.sqrt(np.mean(eb[keep_s] ** 2)) * 1e3:.3f}")
            print("    " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())

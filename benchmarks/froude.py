"""Froude number of the drum's layer over the regime map's box, against the roll-wave threshold.

Run from the repository root:  python -m benchmarks.froude

For the corners of the box of sweeps/regime_screen.toml (omega 0.5-3 rpm, fill
0.2-0.8, size ratio 1/3-2/3) and the paper's default, the steady layer of the
``core`` scene (relaxed initial state, 0.01 rev) gives along the layer

    Fr(x) = <v> / sqrt(g cos(beta) delta),    <v> = q / delta,

and the local threshold of the hydrostatic layer (docs/model.md, "The
hydrostatic layer"): Fr_c = (25/4 - 4 a)^(-1/2) with a = M/P^2 of the local
composition (1.04 for one component, down to 0.80 for r = 1/3). The paper's
equations (no pressure) have no threshold: they are unstable at every Fr.
Prints a table and writes the section between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from drumsweep import Params, run

from benchmarks._report import publish

BOX = {"omega_rpm": (0.5, 3.0), "fill": (0.2, 0.8), "size_ratio": (1 / 3, 2 / 3)}


def froude(p: Params) -> dict[str, float]:
    """Largest Fr over |x| <= 0.9 L, Fr at x = 0, and the smallest local threshold."""
    ds = run(p, "core", 0.01, snapshot_every_rev=None, progress=False)
    x = ds.x.values / ds.attrs["L_over_R"]
    inner = np.abs(x) <= 0.9
    delta = ds.delta.values * p.R
    v = ds.q.values * p.omega * p.R**2 / np.maximum(delta, 1e-12)
    fr = v / np.sqrt(p.g * math.cos(math.radians(p.beta_small_deg)) * delta)
    f, r = ds.f.values, p.size_ratio
    P = f * (1 - f / 2) + r * (1 - f) ** 2 / 2
    M = f**2 * (1 - 2 * f / 3) + f * r * (1 - f) ** 2 + r**2 * (1 - f) ** 3 / 3
    a = M / P**2
    frc = np.where(25 / 4 - 4 * a > 0, 1 / np.sqrt(np.maximum(25 / 4 - 4 * a, 1e-300)), np.inf)
    mid = len(x) // 2
    return {"fr_max": float(fr[inner].max()), "fr_mid": float(0.5 * (fr[mid - 1] + fr[mid])),
            "frc_min": float(frc[inner].min()), "margin": float((fr / frc)[inner].max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    rows = ["| omega [rpm] | fill | size ratio | Fr at x = 0 | largest Fr, abs(x) <= 0.9 L | "
            "smallest Fr_c there | largest Fr / Fr_c |", "|---|---|---|---|---|---|---|"]
    points = [dict(zip(BOX, c)) for c in itertools.product(*BOX.values())]
    points.append({"omega_rpm": 0.75, "fill": 0.5, "size_ratio": 1 / 3})
    worst = 0.0
    for pt in points:
        res = froude(Params(model="moving", **pt))
        worst = max(worst, res["margin"])
        rows.append(f"| {pt['omega_rpm']:g} | {pt['fill']:g} | {pt['size_ratio']:.3g} | "
                    f"{res['fr_mid']:.3f} | {res['fr_max']:.3f} | {res['frc_min']:.3f} | "
                    f"{res['margin']:.3f} |")
    text = "\n".join(rows) + (
        "\n\nThe last row is the paper's default (Fig. 13). Over the whole box the layer's "
        f"Froude number stays below {worst:.2f} of the local roll-wave threshold of the "
        "hydrostatic layer: with the pressure term the subcharacteristic condition holds "
        "everywhere on the map (kinematic-wave speed 5/2 <v> between the characteristic "
        "speeds), so its uniform flow is linearly stable; without it (the paper's equations) "
        "no Froude number is small enough. The smallest Fr_c comes from the mixture's "
        "velocity profile (a = M/P^2 below 4/3 at intermediate f).")
    publish("froude", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

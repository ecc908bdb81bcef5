"""Write tests/data/golden_core.npz: the final state of a default static and a default
moving ``core`` run (1 revolution), used by tests/test_golden.py to show that a change
of code shape leaves the numbers alone.

Run from the repository root:  python tests/make_golden.py   (only when the model's
numbers are meant to change; say why in the commit).
"""

import os

import numpy as np

import drumsweep

HERE = os.path.dirname(os.path.abspath(__file__))
PATH = os.path.join(HERE, "data", "golden_core.npz")
PROFILES = ("delta", "q", "f", "uA", "uB")
SERIES = ("q_mid", "uA_mid", "delta_mid", "f_mid", "layer_volume", "small_volume",
          "total_volume")
MOVING_SERIES = ("beta_upper", "beta_lower", "f_upper", "f_lower")
CASES = {"static": drumsweep.Params(), "moving": drumsweep.Params(model="moving")}
REVOLUTIONS = 1.0


def golden_arrays(model: str) -> dict[str, np.ndarray]:
    ds = drumsweep.run(CASES[model], "core", revolutions=REVOLUTIONS, progress=False)
    names = PROFILES + SERIES + (MOVING_SERIES if model == "moving" else ())
    out = {f"{model}/{n}": ds[n].values for n in names}
    out[f"{model}/bed"] = ds["bed"].values
    return out


def main() -> None:
    arrays = {}
    for model in CASES:
        arrays.update(golden_arrays(model))
    os.makedirs(os.path.dirname(PATH), exist_ok=True)
    np.savez_compressed(PATH, **arrays)
    print(f"{PATH}: {len(arrays)} arrays, {os.path.getsize(PATH) / 1e3:.0f} kB")


if __name__ == "__main__":
    main()

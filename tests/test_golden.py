"""Golden logs: four short trials whose logs' SHA-256 are committed (tests/golden.json), compared under the
pinned numerics, so that a machine or a library that computes other bits fails here, saying which numerics
field differs from the ones they were recorded under.

Regenerate after an intended change of the arithmetic: `python tests/test_golden.py` (then say why in the
commit).
"""

# isort: off
import aifpaper as ap  # first: it pins the arithmetic before numpy loads (when run as a script)

# isort: on
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from aifpaper import numerics
from aifpaper.vae import fused

GOLDEN = Path(__file__).with_name("golden.json")
TRIALS = {  # name: (preset, steps): one static, one moving, one shift, one Table 5.1 cell
    "static": ("focus_static_visible_red", 150),
    "moving": ("focus_moving", 150),
    "shift": ("shift_static_visible", 200),
    "table_5_1": ("modes_visible_closest", 150),
}
CONDITIONS = ("thesis", "ideal")


def log_sha256(log) -> str:
    """SHA-256 of a log's numbers (float64, row-major, in column order) and its mode names."""
    numbers = np.ascontiguousarray(log.drop(columns="mode").to_numpy(np.float64))
    h = hashlib.sha256(numbers.tobytes())
    h.update("\n".join(log.columns).encode())
    h.update("\n".join(map(str, log["mode"])).encode())
    return h.hexdigest()


def run_golden() -> tuple[dict[str, str], dict]:
    """(name -> SHA-256 of its log, the numerics of the runs) for every golden trial, in one batch per condition."""
    hashes, record = {}, None
    for cond in CONDITIONS:
        specs = [dataclasses.replace(ap.presets[p], length=n, condition=cond) for p, n in TRIALS.values()]
        logs = ap.run_trials(specs, progress=False)
        for name, log in zip(TRIALS, logs):
            assert len(log) == TRIALS[name][1] and log.attrs["status"] == "ok"
            hashes[f"{cond}/{name}"] = log_sha256(log)
        record = logs[0].attrs["numerics"]
    return hashes, record


def test_log_sha256_sees_every_part():
    log = ap.run_trials([dataclasses.replace(ap.presets["focus_moving"], length=5)], progress=False)[0]
    base = log_sha256(log)
    changed = log.copy()
    changed.iloc[3, changed.columns.get_loc("mu_yaw")] = np.nextafter(changed["mu_yaw"].iloc[3], np.inf)
    assert log_sha256(changed) != base  # one last bit of one number
    moded = log.copy()
    moded.loc[2, "mode"] = "mean" if moded.loc[2, "mode"] != "mean" else "closest"
    assert log_sha256(moded) != base


@pytest.mark.slow
def test_golden_logs():
    want = json.loads(GOLDEN.read_text())
    got, record = run_golden()
    if got != want["sha256"]:
        bad = sorted(k for k in want["sha256"] if got.get(k) != want["sha256"][k])
        diff = numerics.differences(want["numerics"], record)
        why = (
            "numerics that differ from the recorded ones: "
            + "; ".join(f"{k}: recorded {a!r}, here {b!r}" for k, a, b in ((k, *v) for k, v in diff.items()))
            if diff
            else "the numerics are the recorded ones, so the code (or a library's arithmetic it does not record) "
            "changed: regenerate with `python tests/test_golden.py` if that was intended"
        )
        pytest.fail(f"golden logs differ ({', '.join(bad)}); {why}")


def test_differences_names_the_field():
    rec = numerics.record("fused", "torch", fused.kernel_record())
    assert numerics.differences(rec, rec) == {}
    other = dict(rec, mkl="AUTO", aten="AVX512")
    assert numerics.differences(other, rec) == {"mkl": ("AUTO", rec["mkl"]), "aten": ("AVX512", rec["aten"])}


if __name__ == "__main__":
    hashes, rec = run_golden()
    if rec["numerics"] != "pinned":
        sys.exit("record the golden logs under pinned numerics (unset AIFPAPER_NUMERICS)")
    GOLDEN.write_text(json.dumps({"numerics": rec, "sha256": hashes}, indent=1) + "\n")
    print(f"wrote {GOLDEN}: {len(hashes)} logs")

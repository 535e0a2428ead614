"""A sweep through a Dask cluster gives the same DataFrame as the in-process sweep."""

import dataclasses
import threading

import pandas as pd
import pytest

from aifpaper import sweep
from aifpaper.trial import presets

distributed = pytest.importorskip("distributed")

BASE = dataclasses.replace(presets["precision_baseline"], length=20)
GRID = {"alpha": [0.2, 0.6]}
SEEDS = [0, 1]
TIMEOUT_S = 120  # the whole Dask sweep; a hang fails the test instead of blocking CI


def test_dask_executor_matches_in_process(tiny_vae, tiny_focus):
    expected = sweep.run_sweep(BASE, GRID, SEEDS, vae=tiny_vae, focus=tiny_focus, cache=False, progress=False)
    # in-process workers (threads): nothing to pickle or spawn, and nothing left running if the test fails
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, silence_logs=50
    )
    result, errors = {}, []
    try:
        with distributed.Client(cluster, timeout="30s") as client:

            def work():
                try:
                    result["df"] = sweep.run_sweep(
                        BASE, GRID, SEEDS, vae=tiny_vae, focus=tiny_focus, cache=False, progress=False,
                        executor=client.get_executor(), batch_size=2,
                    )  # fmt: skip
                except BaseException as err:  # re-raised in the test thread below
                    errors.append(err)

            t = threading.Thread(target=work, daemon=True)
            t.start()
            t.join(TIMEOUT_S)
            assert not t.is_alive(), f"the Dask sweep did not finish within {TIMEOUT_S} s"
    finally:
        cluster.close(timeout=30)
    if errors:
        raise errors[0]
    pd.testing.assert_frame_equal(result["df"], expected)
    assert len(expected) == len(GRID["alpha"]) * len(SEEDS) and (expected["status"] == "ok").all()

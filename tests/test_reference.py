"""The original logs in data/reference/ and their loader."""

import numpy as np
import pytest

from aifpaper import reference

NAMES = reference.names()


def raw_rows(name: str) -> np.ndarray:
    """The CSV parsed independently of the loader: (rows, 10) floats."""
    return np.loadtxt(reference.root() / f"{name}.csv", delimiter=",", ndmin=2)


def test_root_is_data_reference():
    root = reference.root()
    assert root.parts[-2:] == ("data", "reference")
    assert (root / "README.md").is_file() and (root / "reference_metrics.json").is_file()


def test_names():
    assert len(NAMES) == 62
    assert NAMES == sorted(NAMES)
    assert "ex6-mean_vs_closest/vis_mean" in NAMES
    assert "ex8-precisions/alpha/alpha0.5" in NAMES
    assert "ex3-attn_change_static_obj_permanence/only_closest" in NAMES
    assert not any(n.endswith(".csv") or "|" in n for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_load_drops_exactly_the_last_row(name):
    raw = raw_rows(name)
    log = reference.load(name)
    assert len(log) == len(raw) - 1
    assert log.attrs == {"source": "original", "name": name, "rows_in_file": len(raw)}
    assert np.array_equal(log["true_v_1"].to_numpy(), raw[:-1, 9])
    assert reference.summary_path(name).is_file()


def test_load_columns_and_values():
    name = "ex6-mean_vs_closest/change_50"
    raw, log = raw_rows(name), reference.load(name, drop_last=False)
    assert len(log) == len(raw) == 493
    expected = ["step", "t", "need_0", "need_1", "est_u_0", "est_v_0", "est_u_1", "est_v_1", "true_u_0",
                "true_v_0", "true_u_1", "true_v_1", "pitch", "yaw", "attended", "mode"]  # fmt: skip
    assert list(log.columns) == expected
    for i, col in enumerate(expected[2:12]):
        assert np.array_equal(log[col].to_numpy(), raw[:, i]), col
    assert log["step"].tolist() == list(range(1, 494))
    assert log["t"].to_numpy() == pytest.approx(log["step"].to_numpy() * 0.0867)
    assert log[["pitch", "yaw"]].isna().all().all()
    assert log["attended"].dtype == np.int64 and (log["attended"] == 0).all()
    assert (log["mode"] == "unknown").all()


def test_attended_follows_needs():
    log = reference.load("ex1-focus_on_static/ex1_blue-in")
    assert (log["need_1"] == 1.0).all() and (log["attended"] == 1).all()


def test_name_aliases():
    a = reference.load("ex3-attn_change_static|obj_permanence/only_closest.csv")
    assert a.attrs["name"] == "ex3-attn_change_static_obj_permanence/only_closest"


def test_unknown_name_lists_close_matches():
    with pytest.raises(KeyError, match="ex6-mean_vs_closest/vis_mean"):
        reference.load("ex6-mean_vs_closest/vis_means")
    with pytest.raises(ValueError, match="alpha0.5"):
        reference.author_summary("ex8-precisions/alpha/alpha05")


def test_author_summary_parsing():
    fields = reference.author_summary("ex1-focus_on_static/ex1_blue-in")
    assert len(fields) == len(reference.FIELDS) == 12
    assert fields[0] == 10.935024653389132
    assert fields[2] is None and fields[3] == 137 and type(fields[3]) is int
    assert fields[11] == 2.6335900475824006


VARIABLES = ("alpha", "beta", "k", "pi")
SWEEPS = [("ex6-mean_vs_closest", "change_")] + [(f"ex8-precisions/{v}", v) for v in VARIABLES]


@pytest.mark.parametrize("folder, prefix", SWEEPS)
def test_combined_txt_is_the_concatenation(folder, prefix):
    # the author's append_datafiles.py: data/<prefix>*.txt in lexicographic order
    data = reference.root() / folder / "data"
    parts = [p.read_text().split() for p in sorted(data.glob(f"{prefix}*.txt"))]
    combined = (data / "combined.txt").read_text().split()
    assert combined == [tok for part in parts for tok in part]


# -----------------------------------------------------------------------------
# reference_metrics.json tables


def assert_matches_author(df, tol=5e-5):
    """Each row's value (JSON, 4 decimals) agrees with the author's .txt of its log."""
    for name, rows in df.groupby("name"):
        want = reference.author_summary(name)
        got = rows["value"].tolist()
        assert got == pytest.approx([np.nan if w is None else w for w in want], abs=tol, nan_ok=True), name


def test_table_5_1():
    df = reference.table_5_1()
    assert len(df) == 4 * 12
    assert set(df["run"]) == {"mean_visible", "mean_invisible", "closest_visible", "closest_invisible"}
    assert set(df["name"]) <= set(NAMES)
    assert_matches_author(df)
    thesis = df.pivot(index="run", columns="metric", values="thesis")
    assert thesis.loc["mean_visible", "red_reach_time"] == 45
    assert thesis.loc["closest_invisible", "red_reach_err"] == 10.63  # printed truncated in the thesis
    assert thesis.notna().sum().sum() == 4 * 8
    assert df["vector_L2"].notna().sum() == 4 * 3


def test_mode_ratios():
    df = reference.mode_ratios()
    assert df["run"].nunique() == 6 and len(df) == 6 * 12
    assert_matches_author(df[df["source"] == "txt"])
    m = df.drop_duplicates("run").set_index("run")["m"]
    assert m["change_20"] == 0.2 and m["change_50_clean"] == 0.5


def test_precision_sweeps():
    df = reference.precision_sweeps()
    assert len(df) == 44 * 12
    assert df.groupby("variable")["setting"].nunique().to_dict() == dict.fromkeys(VARIABLES, 11)
    assert set(df.loc[df["baseline"], "name"]) == {
        "ex8-precisions/alpha/alpha0.5",
        "ex8-precisions/beta/beta0.1",
        "ex8-precisions/k/k0.06",
        "ex8-precisions/pi/pi0.006",
    }
    assert_matches_author(df)

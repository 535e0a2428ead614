"""Tests that kill the mutants mutmut found alive (docs/mutation.md). Expected values come from what the code is
meant to do: closed forms, hand-built inputs and the documented rules, never from what it returns now."""

import hashlib
import io
import json
import math
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from aifpaper import numerics
from aifpaper import vae as V
from aifpaper.analysis import claims
from aifpaper.plumbing import (
    allocator,
    atomic,
    cache,
    checks,
    journal,
    nbstrip,
    paths,
    profiles,
    progress,
    registry,
    sanitise,
)


def test_combined_takes_the_first_failing_verdict_in_its_documented_order():
    order = ["not reproduced", "undecided", "direction only", "sign only"]
    for i, v in enumerate(order):
        assert claims.combined(["reproduced", *order[i:]]) == v
    assert claims.combined([]) == "undecided"
    assert claims.combined(["reproduced", "reproduced"]) == "reproduced"


# -- cache.source_hash: every *.py and *.c file, first 16 hex digits ------------------------------------------------
def test_source_hash_covers_c_files_and_is_16_hex_digits(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "k.c").write_text("int f(void) { return 1; }\n")
    (tmp_path / "notes.txt").write_text("not source")
    first = cache.source_hash(tmp_path)
    assert len(first) == 16 and int(first, 16) >= 0
    (tmp_path / "notes.txt").write_text("other text")
    assert cache.source_hash(tmp_path) == first  # neither *.py nor *.c: not part of the key
    (tmp_path / "k.c").write_text("int f(void) { return 2; }\n")
    assert cache.source_hash(tmp_path) != first  # the kernel's source is


def test_source_hash_tells_apart_trees_whose_bytes_run_together(tmp_path):
    # without a boundary after each path and each file, {a.py: "b.pyX"} and {a.py: "", b.py: "X"} would both
    # hash the stream "a.pyb.pyX"
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir(), two.mkdir()
    (one / "a.py").write_text("b.pyX")
    (two / "a.py").write_text("")
    (two / "b.py").write_text("X")
    assert cache.source_hash(one) != cache.source_hash(two)


# -- sanitise: a backslash URL is protocol-relative in a browser ----------------------------------------------------
@pytest.mark.parametrize("url", ["\\\\example.org/x.png", "/abs/x.png", "//example.org/x.png", "https://e.org/x"])
def test_a_url_that_leaves_the_folder_is_not_relative(url):
    assert not sanitise._relative(url)
    assert "src" not in sanitise.fragment(f'<img src="{url}" alt="a">')


def test_a_relative_image_path_is_kept():
    assert sanitise._relative("figures/fig_a.png")
    assert 'src="figures/fig_a.png"' in sanitise.fragment('<img src="figures/fig_a.png">')


# -- registry: names are non-empty strings, functions callable, messages name the kind ------------------------------
@pytest.mark.parametrize("name", ["", 3, None])
def test_a_registry_name_must_be_a_non_empty_string(name):
    table = {}
    with pytest.raises(ValueError, match=rf"^an action rule needs a non-empty string name, got {name!r}$"):
        registry.add(table, "action rule", name, lambda g, j: g, "(g, j) -> (B, 2)")
    assert table == {}


def test_a_registry_entry_must_be_callable_and_new():
    table = {}
    with pytest.raises(ValueError, match=r"^action rule 'r': expected a function \(g, j\) -> \(B, 2\), got 3$"):
        registry.add(table, "action rule", "r", 3, "(g, j) -> (B, 2)")
    registry.add(table, "action rule", "r", abs, "(g, j) -> (B, 2)")
    with pytest.raises(ValueError, match=r"^action rule 'r' is already registered; registered: r$"):
        registry.add(table, "action rule", "r", abs, "(g, j) -> (B, 2)")
    assert registry.position(table, "action rule", "r") == 0
    with pytest.raises(ValueError, match=r"^action rule 'q' is not registered; registered: r$"):
        registry.position(table, "action rule", "q")


# -- vae.files: messages for a missing bundle, save_focus's count check ---------------------------------------------
def test_a_missing_folder_is_not_called_a_single_file_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError) as err:
        V.read_card(tmp_path / "nothing")
    assert str(err.value).startswith(f"VAE bundle {tmp_path / 'nothing'} is missing; regenerate it")
    assert "single-file" not in str(err.value) and "interrupted" not in str(err.value)
    (tmp_path / "old.pt").write_bytes(b"x")
    with pytest.raises(FileNotFoundError) as err:
        V.read_card(tmp_path / "old.pt")
    assert str(err.value).startswith(f"VAE bundle {tmp_path / 'old'} is missing ({tmp_path / 'old.pt'} is a single")


def test_save_focus_refuses_a_count_other_than_the_models_objects(tmp_path):
    import shutil

    shutil.copytree(V.DEFAULT_BUNDLE, tmp_path / "b")
    k = V.read_card(tmp_path / "b")["config"]["n_objects"]
    with pytest.raises(ValueError, match=rf"^save_focus: 1 focus sets for {tmp_path / 'b'}, which has {k} objects$"):
        V.save_focus([V.load_focus(tmp_path / "b")[0]], [1.0], tmp_path / "b")


# -- cache.read_json: a folder in an entry's place; warnings point at the caller ------------------------------------
def test_a_folder_outside_the_cache_is_refused_without_calling_it_a_link(tmp_path):
    (tmp_path / "elsewhere" / "cell.json").mkdir(parents=True)
    (tmp_path / "cache").mkdir()
    entry, root = tmp_path / "elsewhere" / "cell.json", tmp_path / "cache"
    with pytest.raises(ValueError) as err:
        cache.read_json(entry, "cell", root=root)
    assert str(err.value) == (
        f"cache entry {entry} is a folder outside the cache folder {root}; not removed: move it away and rerun"
    )
    assert entry.is_dir()


def test_the_warnings_of_read_json_name_its_caller(tmp_path):
    inside = tmp_path / "target"
    inside.mkdir()
    (tmp_path / "link.json").symlink_to(inside)
    (tmp_path / "folder.json").mkdir()
    (tmp_path / "bad.json").write_text("{")
    for name, says in (("link.json", "is a link to the folder"), ("folder.json", "is a folder, not a file"),
                       ("bad.json", "is unreadable (JSONDecodeError)")):  # fmt: skip
        with pytest.warns(UserWarning, match=rf"^cache entry .*{name} {re.escape(says)}") as record:
            assert cache.read_json(tmp_path / name, "k") is None
        (w,) = record
        if "MUTANT_UNDER_TEST" in os.environ:  # mutmut's trampolines add frames between the test and read_json
            assert Path(w.filename).name != "cache.py", name
        else:
            assert w.filename == __file__, name
        assert not (tmp_path / name).exists()
    assert inside.is_dir()  # a link loses only itself


def test_notebooks_outside_a_checkout_is_one_line(monkeypatch):
    monkeypatch.setattr(paths, "repo", lambda: None)
    with pytest.raises(FileNotFoundError) as err:
        paths.notebooks()
    assert str(err.value) == (
        "the notebooks ship with the repository, not with the installed package: clone it to run them"
    )


# -- nbstrip: cells without metadata or source, keys in any order ---------------------------------------------------
def test_strip_fills_in_what_a_cell_lacks_and_sorts_the_keys():
    nb = {"nbformat_minor": 5, "nbformat": 4, "metadata": {"widgets": {}},
          "cells": [{"source": "x = 'é'\ny", "cell_type": "code", "execution_count": 3,
                     "outputs": [{"output_type": "stream", "name": "stdout", "text": "1"}]},
                    {"cell_type": "markdown"}]}  # fmt: skip
    out = nbstrip.strip(json.dumps(nb))
    want = {"cells": [{"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [],
                       "source": ["x = 'é'\n", "y"]},
                      {"cell_type": "markdown", "metadata": {}, "source": []}],
            "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
                         "language_info": {"name": "python"}},
            "nbformat": 4, "nbformat_minor": 5}  # fmt: skip
    assert json.loads(out) == want
    keys = [line.strip().split('"')[1] for line in out.splitlines() if line.startswith(' "')]
    assert keys == ["cells", "metadata", "nbformat", "nbformat_minor"]  # sorted, as nbformat writes them
    assert "'é'" in out and out.endswith("}\n")  # non-ASCII as is


def test_strip_keeps_a_byte_that_is_not_utf8_and_escapes_a_json_surrogate():
    # main decodes stdin with surrogateescape: the byte \xe9 stands in the text as the lone surrogate \udce9
    text = json.dumps({"cells": [{"cell_type": "markdown", "metadata": {}, "source": ["caf\udce9", "\ud800"]}],
                       "metadata": {}, "nbformat": 4, "nbformat_minor": 5}, ensure_ascii=False)  # fmt: skip
    text = text.replace('"\ud800"', '"\\ud800"')  # the second one as a JSON escape, as a notebook holds it
    out = nbstrip.strip(text)
    assert '"caf\udce9"' in out  # written back as the byte it stands for
    assert '"\\ud800"' in out and "\ud800" not in out  # an escape stays an escape


# -- sanitise.page: what no page may hold, whoever wrote it -----------------------------------------------------------
def test_page_strips_handlers_and_script_urls_and_keeps_the_rest():
    from bs4 import BeautifulSoup

    soup = BeautifulSoup(
        '<div onclick="a()" ONMOUSEOVER="b()" class="c d">x</div>'
        '<a id="1" href="java\n script:alert(1)">1</a><a id="2" href=" JAVASCRIPT:alert(2)">2</a>'
        '<img src="VBScript:x" alt="v"><form action="javascript:y"></form>'
        '<a id="3" href="ok.html" title="javascript: is a scheme">3</a>'
        "<script>1</script><iframe src='f'></iframe><svg><foreignObject>f</foreignObject>"
        '<a id="4" xlink:href="javascript:alert(5)">s</a></svg>',
        "html.parser",
    )
    sanitise.page(soup)
    got = {el.get("id") or el.name: dict(el.attrs) for el in soup.find_all(True)}
    assert got == {
        "div": {"class": ["c", "d"]},
        "1": {"id": "1"},
        "2": {"id": "2"},
        "img": {"alt": "v"},
        "form": {},
        "3": {"id": "3", "href": "ok.html", "title": "javascript: is a scheme"},
        "svg": {},
        "4": {"id": "4"},
    }


def test_an_image_keeps_a_data_uri_and_its_alt_text_whatever_it_says():
    uri = "data:image/png;base64,iVBORw0KGgo="
    out = sanitise.fragment(f'<img src="{uri}" alt="Figure: a plot"><a href="{uri}">x</a>')
    assert f'<img src="{uri}" alt="Figure: a plot">' in out  # alt is text, not a URL
    assert "<a" in out and "data:" not in out.split("<a", 1)[1]  # a data: URL nowhere but in an image


# -- nbstrip.main and post_save, in this process -------------------------------------------------------------------
def _stdin(monkeypatch, data: bytes) -> None:
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))


def test_main_strips_stdin_to_stdout(monkeypatch, capfdbinary):
    nb = {"cells": [{"cell_type": "code", "execution_count": 1, "metadata": {}, "outputs": [{"x": 1}],
                     "source": ["caf\xe9\n"]}], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}  # fmt: skip
    _stdin(monkeypatch, json.dumps(nb).encode().replace(b"\\u00e9", b"\xe9"))  # a Latin-1 byte: not UTF-8
    assert nbstrip.main() == 0
    out, err = capfdbinary.readouterr()
    assert err == b"" and b'"caf\xe9\\n"' in out and b'"outputs": []' in out  # the byte as it came


def test_main_refuses_too_deep_a_notebook_in_one_line(monkeypatch, capfdbinary):
    deep = b'{"cells": ' + b"[" * (nbstrip.DEPTH + 10) + b"]" * (nbstrip.DEPTH + 10) + b"}"
    _stdin(monkeypatch, deep)
    assert nbstrip.main() == 1
    out, err = capfdbinary.readouterr()
    assert out == b""
    assert err == b"nbstrip: error: the notebook nests deeper than 100,000 levels: it cannot be stripped\n"


def _repo(tmp_path: Path):
    """A scratch repository whose clean filter drops the text OUTPUT (as nbstrip drops outputs)."""

    def git(*args: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@example.org", *args], cwd=tmp_path,
                              capture_output=True, text=True, check=check, timeout=60)  # fmt: skip

    git("init", "-q", ".")
    git("config", "filter.strip.clean", "sed s/OUTPUT//")
    (tmp_path / ".gitattributes").write_text("*.ipynb filter=strip\n")
    (tmp_path / "a.ipynb").write_text("cell\n")
    git("add", ".gitattributes", "a.ipynb")
    git("commit", "-q", "-m", "x")
    return git


def test_post_save_lets_git_record_a_notebook_whose_stripped_form_is_unchanged(tmp_path, capfd):
    git = _repo(tmp_path)
    nb = tmp_path / "a.ipynb"
    nb.write_text("cellOUTPUT\n")  # run and saved: the stripped form is what git holds
    assert git("status", "--porcelain").stdout == " M a.ipynb\n"  # listed: the size differs
    nbstrip.post_save({"type": "file"}, str(nb))  # not a notebook: left alone
    assert git("status", "--porcelain").stdout == " M a.ipynb\n"
    nbstrip.post_save({"type": "notebook"}, str(nb))
    assert git("status", "--porcelain").stdout == ""
    assert capfd.readouterr() == ("", "")  # git's output is not the lab's


def test_post_save_stages_no_real_change_and_no_untracked_notebook(tmp_path):
    git = _repo(tmp_path)
    (tmp_path / "a.ipynb").write_text("edited\n")
    (tmp_path / "new.ipynb").write_text("new\n")
    for name in ("a.ipynb", "new.ipynb"):
        nbstrip.post_save({"type": "notebook"}, str(tmp_path / name))
    assert git("diff", "--cached", "--name-only").stdout == ""  # nothing staged
    assert git("ls-files").stdout.split() == [".gitattributes", "a.ipynb"]
    nbstrip.post_save({"type": "notebook"}, str(tmp_path / "missing" / "x.ipynb"))  # no such folder: ignored


# -- profiles ---------------------------------------------------------------------------------------------------------
def test_profiles_scale_lengths_and_name_their_figures(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.BUILD_ENV, str(tmp_path / "b" / "c"))  # not there yet: created with its parents
    monkeypatch.delenv(paths.FIGURES_ENV, raising=False)
    monkeypatch.delenv("AIFPAPER_PROFILE", raising=False)
    assert profiles.get() is profiles.PROFILES["default"] and (tmp_path / "b" / "c" / "figures-default").is_dir()
    monkeypatch.setenv(paths.BUILD_ENV, str(tmp_path))
    monkeypatch.setenv("AIFPAPER_PROFILE", "smoke")
    smoke = profiles.get()
    assert smoke is profiles.PROFILES["smoke"] and (tmp_path / "figures").is_dir()
    assert profiles.get() is smoke  # the folder exists now: fine
    assert [smoke.length(n) for n in (400, 86, 10)] == [100, 22, 20]  # n / 4, rounded, at least 20
    default = profiles.get("default")
    assert default.figures == tmp_path / "figures-default" and default.figures.is_dir()
    assert default.length(400) == 400 and default.seeds == 5 and default.train == "shipped"
    assert profiles.PROFILES["full"].train == "full"
    with pytest.raises(ValueError, match=r"^profile = 'huge' is not one of \['default', 'full', 'smoke'\]$"):
        profiles.get("huge")


def test_fragment_keeps_only_its_own_tags_and_schemes():
    out = sanitise.fragment('<map name="m"><area href="x.html"></map><a href="tel:123">t</a><a href="ftp://e.org/f">f</a>'
                            '<a href="mailto:a@e.org">m</a><table><tr><td colspan="2">1</td></tr></table>')  # fmt: skip
    assert "<map" not in out and "<area" not in out  # image maps are off the allow-list
    assert "tel:" not in out and "ftp:" not in out  # http(s), mailto and data only
    assert 'href="mailto:a@e.org"' in out and '<td colspan="2">1</td>' in out
    assert out.count('rel="noopener noreferrer"') == 3  # every link


# -- checks.flag: a boolean as a CSV gives it back ----------------------------------------------------------------
def test_flag_reads_true_and_1_in_any_case_and_nothing_else():
    assert [checks.flag(v) for v in (True, "True", "TRUE", "true", "1", 1)] == [True] * 6
    assert [checks.flag(v) for v in (False, "False", "0", 0, "yes", "", None, 2)] == [False] * 8


# -- cache: entries, jsonable, the schema of a sweep row --------------------------------------------------------------
def test_an_entry_is_its_key_its_data_and_their_sha256(tmp_path):
    data = {"z": 1, "a": [1.5, None]}
    cache.write_json(tmp_path / "e.json", "k1", data)
    text = (tmp_path / "e.json").read_text()
    entry = json.loads(text)
    digest = hashlib.sha256(json.dumps({"key": "k1", "data": data}, sort_keys=True).encode()).hexdigest()
    assert entry == {"key": "k1", "sha256": digest, "data": data}
    assert text.index('"z"') < text.index('"a"')  # the data in its own order
    assert cache.read_json(tmp_path / "e.json", "k1", required=("z", "a")) == data
    assert cache.read_json(tmp_path / "none.json", "k1") is None  # no entry: no warning


@pytest.mark.parametrize(
    "content, problem",
    [('{"key": "k", "sha256": "0", "data": 3}', "not an entry of this cache"),
     ("[1, 2]", "not an entry of this cache"),
     (b"\xff\xfe", r"unreadable \(UnicodeDecodeError\)"),
     ("", r"unreadable \(JSONDecodeError\)"),
     ("other key", r"for another key \('k2'\)"),
     ("edited", r"corrupt or edited \(checksum mismatch\)"),
     ("lacks b", r"missing the fields \['b'\]"),
     ("implausible", r"implausible \(a is 1\)")],
)  # fmt: skip
def test_a_bad_entry_is_removed_with_one_warning_naming_it(tmp_path, content, problem):
    f = tmp_path / "e.json"
    if content == "other key":
        cache.write_json(f, "k2", {"a": 1})
    elif content in ("edited", "lacks b", "implausible"):
        cache.write_json(f, "k", {"a": 1})
        if content == "edited":
            f.write_text(f.read_text().replace('"a": 1', '"a": 2'))
    elif isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content)
    required = ("a", "b") if content == "lacks b" else ("a",)
    check = (lambda d: f"a is {d['a']}") if content == "implausible" else (lambda d: None)
    with pytest.warns(UserWarning, match=rf"^cache entry {re.escape(str(f))} is {problem}; removed it, recomputing$"):
        assert cache.read_json(f, "k", required, check) is None
    assert not f.exists()


def test_a_fifo_is_not_read(tmp_path):
    f = tmp_path / "e.json"
    os.mkfifo(f)
    with pytest.warns(UserWarning, match=r"is not a regular file; removed it, recomputing$"):
        assert cache.read_json(f, "k") is None
    assert not f.exists()


def test_jsonable_turns_containers_and_numpy_into_json():
    got = cache.jsonable({1: (np.float32(1.5), float("nan"), np.float64("nan")), "a": np.array([[1, 2]]),
                          "b": np.int64(3), "c": np.bool_(True), "d": "s", "e": None, "f": True})  # fmt: skip
    assert got == {"1": [1.5, None, None], "a": [[1, 2]], "b": 3, "c": True, "d": "s", "e": None, "f": True}
    assert type(got["1"][0]) is float and type(got["b"]) is int and type(got["c"]) is bool
    assert json.loads(json.dumps(got, allow_nan=False)) == got


def test_reach_max_px_is_the_distance_to_the_farthest_corner():
    assert cache.reach_max_px((-10.0, 42.0), (16.0, 16.0)) == pytest.approx(math.hypot(26.0, 26.0))
    assert cache.reach_max_px((0.0, 40.0), (10.0, 5.0)) == pytest.approx(math.hypot(30.0, 35.0))
    assert cache.reach_max_px((0.0, 40.0), (35.0, 2.0)) == pytest.approx(math.hypot(35.0, 38.0))
    assert cache.reach_max_px((-10.0, 42.0), (30.0, 30.0)) == pytest.approx(math.hypot(40.0, 40.0))


ROW_FIELDS = ("status", "error", "steps", "numerics", "reach_error", "reach_error_vector", "reach_stability",
              "reach_time", "perception_error", "perception_error_vector", "opm", "angle_std_other",
              "free_metric")  # fmt: skip


def good_row(**change) -> dict:
    row = {"status": "ok", "error": None, "steps": 30, "numerics": dict.fromkeys(numerics.FIELDS, "-"),
           "reach_error": 10.0, "reach_error_vector": 0.0, "reach_stability": None, "reach_time": 29,
           "perception_error": 0.0, "perception_error_vector": 2.5, "opm": math.inf, "angle_std_other": math.pi,
           "free_metric": -5.0}  # fmt: skip
    return row | change


@pytest.mark.parametrize(
    "change",
    [{}, {"reach_error": 10.0 * (1 + 0.5e-9)}, {"reach_error": 0}, {"reach_time": 0}, {"opm": 0.0},
     {"angle_std_other": math.pi * (1 + 0.5e-9)}, {"angle_std_other": 0}, {"free_metric": 1e300},
     {"steps": 1, "reach_time": 0}, {"reach_stability": 10.0}, {"perception_error": 1e300}, {"opm": 2},
     {"angle_std_other": None}, {"reach_error": 10.0 * (1 + 1e-9)}, {"angle_std_other": math.pi * (1 + 1e-9)},
     {"status": "diverged", "error": "boom", **dict.fromkeys(ROW_FIELDS[4:])},
     {"steps": 0, **dict.fromkeys(ROW_FIELDS[4:])}],
)  # fmt: skip
def test_sweep_row_accepts_what_a_trial_can_give(change):
    assert cache.sweep_row(ROW_FIELDS, 30, 10.0, numerics.FIELDS)(good_row(**change)) is None


@pytest.mark.parametrize(
    "change, reason",
    [({"reach_error": 10.0 * (1 + 2e-9)}, "reach_error = "), ({"reach_error": -1e-12}, "reach_error = "),
     ({"reach_error_vector": 10.5}, "reach_error_vector = 10.5 is outside"),
     ({"reach_stability": 10.5}, "reach_stability = 10.5"), ({"reach_time": 30}, "reach_time = 30"),
     ({"reach_time": -1}, "reach_time = -1"), ({"reach_time": 3.0}, "reach_time = 3.0"),
     ({"reach_time": True}, "reach_time = True, not a number"),
     ({"perception_error": -1e-300}, "perception_error = -1e-300 is negative"),
     ({"perception_error_vector": -0.5}, "perception_error_vector = -0.5 is negative"),
     ({"perception_error": math.inf}, "perception_error = inf, not finite"),
     ({"perception_error": math.nan}, "perception_error = nan, not finite"),
     ({"opm": -math.inf}, "opm = -inf, not finite"), ({"opm": -0.1}, "opm = -0.1 is negative"),
     ({"opm": math.nan}, "opm = nan"), ({"angle_std_other": math.pi * (1 + 2e-9)}, "angle_std_other = "),
     ({"angle_std_other": -0.1}, "angle_std_other = -0.1"), ({"free_metric": math.inf}, "free_metric = inf"),
     ({"free_metric": "1"}, "free_metric = '1', not a number"),
     ({"reach_error": None}, "reach_error = None on a completed trial of 30 steps"),
     ({"perception_error_vector": None}, "perception_error_vector = None on a completed trial"),
     ({"status": "diverged", "error": "boom"}, "reach_error = 10.0 on a row with no metrics"),
     ({"steps": 0}, "reach_error = 10.0 on a row with no metrics"),
     ({"status": "diverged", "error": None, **dict.fromkeys(ROW_FIELDS[4:])}, "error = None on a row of status"),
     ({"status": "diverged", "error": 3, **dict.fromkeys(ROW_FIELDS[4:])}, "error = 3 on a row of status"),
     ({"error": "x"}, "error = 'x' on a row of status 'ok'"), ({"status": "hacked"}, "status = 'hacked', not one"),
     ({"status": 1}, "status = 1, not one of 'ok', 'diverged'"), ({"steps": 31}, "steps = 31, not an integer in"),
     ({"steps": -1}, "steps = -1"), ({"steps": True}, "steps = True"), ({"steps": 30.0}, "steps = 30.0"),
     ({"numerics": "x"}, "numerics = 'x', not a record"),
     ({"numerics": {"numerics": "-"}}, "numerics lacking the fields ['decoder'"),
     ({"numerics": dict.fromkeys((*numerics.FIELDS, "gpu"), "-")}, "numerics holding fields numerics.FIELDS does "
                                                                     "not have: ['gpu']"),
     ({"numerics": dict.fromkeys(numerics.FIELDS, 1)}, "numerics with values that are not strings: ['numerics'"),
     ({"seed": 1}, "holding fields no sweep row has: ['seed']")],
)  # fmt: skip
def test_sweep_row_refuses_what_no_trial_gives(change, reason):
    problem = cache.sweep_row(ROW_FIELDS, 30, 10.0, numerics.FIELDS)(good_row(**change))
    assert problem is not None and problem.startswith(reason), problem


def test_sweep_row_needs_every_field():
    row = good_row()
    del row["opm"]
    assert cache.sweep_row(ROW_FIELDS, 30, 10.0, numerics.FIELDS)(row) == "missing the fields ['opm']"


# -- paths: where the data is, in a wheel and in a checkout ------------------------------------------------------------
def _layout(tmp_path: Path, wheel: bool, checkout: bool, sibling: bool) -> Path:
    pkg = tmp_path / "aifpaper"
    pkg.mkdir()
    if wheel:
        (pkg / "data" / "reference").mkdir(parents=True)
    if checkout:
        (tmp_path / "pyproject.toml").write_text("")
    if sibling:
        (tmp_path / "data" / "reference").mkdir(parents=True)
    return pkg


@pytest.mark.parametrize(
    "wheel, checkout, sibling, where",
    [(True, False, False, "aifpaper/data"), (True, True, True, "aifpaper/data"), (False, True, True, "data"),
     (False, False, True, None), (False, True, False, None)],
)  # fmt: skip
def test_data_is_the_wheels_else_the_checkouts(tmp_path, monkeypatch, wheel, checkout, sibling, where):
    monkeypatch.setattr(paths, "PACKAGE", _layout(tmp_path, wheel, checkout, sibling))
    assert paths.repo() == (tmp_path if checkout else None)
    if where is not None:
        assert paths.data("ideal", "card.json") == tmp_path / where / "ideal" / "card.json"
        return
    with pytest.raises(FileNotFoundError) as err:
        paths.data()
    assert str(err.value) == (
        f"the package data (shipped VAEs, reference logs) is neither in {tmp_path / 'aifpaper' / 'data'} (an "
        "installed package) nor in a checkout's data/ folder; reinstall aifpaper"
    )


def test_build_is_the_variable_else_the_checkouts_else_the_user_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "PACKAGE", _layout(tmp_path, False, True, False))
    monkeypatch.setenv(paths.BUILD_ENV, str(tmp_path / "b"))
    assert paths.build("x", "y") == tmp_path / "b" / "x" / "y"
    monkeypatch.setenv(paths.BUILD_ENV, "")
    assert paths.build("x") == tmp_path / "build" / "x"
    monkeypatch.setattr(paths, "PACKAGE", tmp_path / "site" / "aifpaper")  # installed: no checkout
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert paths.build() == tmp_path / "xdg" / "aifpaper"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert paths.build("k") == tmp_path / "home" / ".cache" / "aifpaper" / "k"
    assert paths.committed_figures() == tmp_path / "home" / ".cache" / "aifpaper" / "figures-default"
    with pytest.raises(FileNotFoundError, match="^the notebooks ship with the repository"):
        paths.notebooks()


def test_figures_follow_the_variable_else_the_profile(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "PACKAGE", _layout(tmp_path, False, True, False))
    monkeypatch.delenv(paths.BUILD_ENV, raising=False)
    monkeypatch.setenv(paths.FIGURES_ENV, str(tmp_path / "f"))
    assert paths.figures("smoke") == tmp_path / "f"
    monkeypatch.setenv(paths.FIGURES_ENV, "")
    assert paths.figures("smoke") == tmp_path / "build" / "figures"
    assert paths.figures("full") == tmp_path / "build" / "figures-full"
    assert paths.committed_figures() == tmp_path / "figures"
    assert paths.notebooks() == tmp_path / "notebooks"


# -- checks: the validation of config fields ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "value, real",
    [(1, True), (1.5, True), (np.float32(2), True), (np.int64(3), True), (True, False), (np.bool_(True), False),
     ("1", False), (1j, False), (np.complex64(1), False), (None, False)],
)  # fmt: skip
def test_is_real(value, real):
    assert checks.is_real(value) is real


@pytest.mark.parametrize(
    "value, kw, ok",
    [(0.0, {"lo": 0.0}, True), (0.0, {"lo": 0.0, "lo_open": True}, False), (1.0, {"hi": 1.0}, True),
     (1.0, {"hi": 1.0, "hi_open": True}, False), (-1e300, {}, True), (math.inf, {}, False), (math.nan, {}, False),
     (np.float64(0.5), {"lo": 0, "hi": 1}, True), (2, {"lo": 0, "hi": 1}, False), (-0.1, {"lo": 0}, False)],
)  # fmt: skip
def test_number_bounds_open_and_closed(value, kw, ok):
    if ok:
        checks.number("C", "x", value, **kw)
    else:
        with pytest.raises(ValueError, match=r"^C\.x = .* is outside the valid range "):
            checks.number("C", "x", value, **kw)


def test_number_names_the_range_with_its_brackets_and_unit():
    with pytest.raises(ValueError) as err:
        checks.number("C", "x", 5, 0, 1, hi_open=True, unit=" px")
    assert str(err.value) == "C.x = 5 is outside the valid range [0, 1) px"
    with pytest.raises(ValueError) as err:
        checks.number("C", "x", -1, 0, lo_open=True)
    assert str(err.value) == "C.x = -1 is outside the valid range (0, inf)"
    with pytest.raises(ValueError) as err:
        checks.number("C", "x", "0.2", 0, 1)
    assert str(err.value) == "C.x = '0.2' is a str, not a number; valid range [0, 1]"
    with pytest.raises(ValueError) as err:
        checks.number("C", "x", True)
    assert str(err.value) == "C.x = True is a bool, not a number; valid range (-inf, inf)"


def test_integer_and_index():
    checks.integer("C", "n", 0, lo=0)
    checks.integer("C", "n", np.int64(-5))
    for bad in (-1, 1.0, True, "1", np.float64(1)):
        with pytest.raises(ValueError, match=r"^C\.n = .* is outside the valid range: an integer >= 0 steps$"):
            checks.integer("C", "n", bad, lo=0, unit=" steps")
    with pytest.raises(ValueError, match=r"^C\.n = 1\.5 is outside the valid range: an integer$"):
        checks.integer("C", "n", 1.5)
    for good in (0, 2, np.int32(1)):
        checks.index("C", "k", good, 3)
    for bad in (-1, 3, True, 1.0):
        with pytest.raises(ValueError, match=r"^C\.k = .* is outside the valid range: an integer in \[0, 2\]$"):
            checks.index("C", "k", bad, 3)


def test_reals_and_choice():
    assert checks.reals("C", "v", [1, np.float32(2.5)], n=2, lo=0, hi=3) == (1.0, 2.5)
    assert checks.reals("C", "v", (0.0, 3.0), lo=0, hi=3) == (0.0, 3.0)
    for bad in ([], [1], [1, 2, 3], 5, ["1", 2], [True, 1], [math.nan, 1], [math.inf, 1], [-1, 1], [1, 4]):
        with pytest.raises(ValueError, match=r"^C\.v = .* is outside the valid range: 2 finite numbers in \[0, 3\]$"):
            checks.reals("C", "v", bad, n=2, lo=0, hi=3)
    with pytest.raises(ValueError, match=r"valid range: one or more finite numbers in \[-inf, inf\]$"):
        checks.reals("C", "v", [])
    checks.choice("C", "m", "a", ("a", "b"))
    with pytest.raises(ValueError, match=r"^C\.m = 'c' is not one of \['a', 'b'\]$"):
        checks.choice("C", "m", "c", ("a", "b"))


# -- atomic ------------------------------------------------------------------------------------------------------------
def test_atomic_write_goes_through_a_temporary_file_beside_the_target(tmp_path):
    seen = []

    def writer(tmp: str):
        seen.append(Path(tmp))
        Path(tmp).write_text("new")

    target = tmp_path / "sub" / "out.csv"
    old = os.umask(0o027)
    try:
        assert atomic.write(target, writer) == target
    finally:
        os.umask(old)
    (tmp,) = seen
    assert tmp.parent == target.parent and tmp.name.startswith(".out-") and tmp.suffix == ".csv"
    assert target.read_text() == "new" and not tmp.exists()
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # 0o666 less the umask, not mkstemp's 0o600
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.csv"]


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_atomic_write_that_fails_leaves_the_target_and_no_temporary_file(tmp_path, error):
    target = tmp_path / "out.txt"
    target.write_text("old")

    def writer(tmp: str):
        Path(tmp).write_text("half")
        raise error("stop")

    with pytest.raises(error):
        atomic.write(target, writer)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    assert atomic.write_text(tmp_path / "t.txt", "é\n") == tmp_path / "t.txt"
    assert (tmp_path / "t.txt").read_text() == "é\n"


# -- claims: the verdict rule ------------------------------------------------------------------------------------------
def test_at_matches_float_keys_within_the_relative_tolerance():
    got = claims.at([1 / 7, 0.1429, 0.1432, "0.142857", None, "x", np.nan, -1 / 7], 1 / 7)
    assert got.tolist() == [True, True, False, True, False, False, False, False]  # 0.1432: 2.2e-3 off, > 1e-3
    assert claims.at([1e-4, 1.0009e-4, 1.0011e-4], 1e-4).tolist() == [True, True, False]  # relative, not absolute


def test_seed_stats_of_per_seed_values():
    s = claims.SeedStats.of([1.0, 3.0, None, np.nan, "x"])
    assert (s.mean, s.n) == (2.0, 2) and s.sd == pytest.approx(math.sqrt(2.0))  # ddof 1
    one = claims.SeedStats.of([5.0])
    assert (one.mean, one.n) == (5.0, 1) and math.isnan(one.sd)
    none = claims.SeedStats.of([])
    assert none.n == 0 and math.isnan(none.mean) and math.isnan(none.sd)
    assert claims.SeedStats.of([True, False, True]).mean == pytest.approx(2 / 3)  # booleans count as 0 / 1


def _s(mean, sd, n=3):
    return claims.SeedStats(mean, sd, n)


def test_beyond_spread_is_strict_and_combines_the_sds_in_quadrature():
    assert claims.beyond_spread(_s(5.0001, 3.0), _s(0.0, 4.0)) and claims.beyond_spread(_s(0.0, 3.0), _s(5.0001, 4.0))
    assert not claims.beyond_spread(_s(5.0, 3.0), _s(0.0, 4.0))  # exactly sqrt(9 + 16): not beyond
    assert not claims.beyond_spread(_s(7.6, 3.0), _s(0.0, 7.0))  # hypot(3, 7) = 7.616 > 7.6


@pytest.mark.parametrize(
    "larger, smaller, thesis, want",
    [(_s(10, 1), _s(0, 1), 10.0, "reproduced"), (_s(10, 1), _s(0, 1), 20.0, "reproduced"),
     (_s(10, 1), _s(0, 1), 5.0, "reproduced"), (_s(10, 1), _s(0, 1), 20.0001, "sign only"),
     (_s(10, 1), _s(0, 1), 4.9999, "sign only"), (_s(10, 1), _s(0, 1), 0.0, "sign only"),
     (_s(10, 1), _s(0, 1), np.nan, "sign only"), (_s(10, 1), _s(0, 1), -10.0, "sign only"),
     (_s(10, 1), _s(0, 1), None, "reproduced"), (_s(1, 1), _s(0, 1), None, "direction only"),
     (_s(0, 1), _s(0, 1), 1.0, "not reproduced"), (_s(0, 1), _s(10, 1), 1.0, "not reproduced"),
     (_s(10, 1, n=1), _s(0, 1), 10.0, "undecided"), (_s(10, 1), _s(0, 1, n=1), 10.0, "undecided"),
     (_s(10, 1, n=2), _s(0, 1, n=2), 10.0, "reproduced"), (_s(10, np.nan), _s(0, 1), 10.0, "undecided"),
     (_s(np.inf, 1), _s(0, 1), 10.0, "undecided"), (_s(10, 1), _s(np.nan, 1), 10.0, "undecided")],
)  # fmt: skip
def test_verdict_by_order_spread_and_size(larger, smaller, thesis, want):
    assert claims.verdict(larger, smaller, thesis) == want


def test_a_comparison_row_holds_both_effects_and_the_verdict():
    row = claims.comparison("closest drifts", "reach_error", "px", ("closest", _s(6.0, 1.0)), ("mean", _s(2.0, 2.0)),
                            2.0)  # fmt: skip
    assert row == {"claim": "closest drifts", "metric": "reach_error", "unit": "px", "larger": "closest",
                   "smaller": "mean", "larger_mean": 6.0, "larger_sd": 1.0, "larger_n": 3, "smaller_mean": 2.0,
                   "smaller_sd": 2.0, "smaller_n": 3, "ours_effect": 4.0, "ours_spread": pytest.approx(math.sqrt(5)),
                   "thesis_effect": 2.0, "effect_ratio": 2.0, "verdict": "reproduced"}  # fmt: skip
    for thesis in (None, 0.0):
        row = claims.comparison("c", "m", "px", ("a", _s(6.0, 1.0)), ("b", _s(2.0, 2.0)), thesis)
        assert math.isnan(row["effect_ratio"]) and row["verdict"] == "sign only"
    assert math.isnan(claims.comparison("c", "m", "px", ("a", _s(6, 1)), ("b", _s(2, 2)), None)["thesis_effect"])
    summary = claims.summary_row("all", [{"verdict": "reproduced"}, {"verdict": "direction only"}])
    assert summary == {"claim": "all", "metric": "all of the above", "verdict": "direction only"}


# -- journal, progress, allocator --------------------------------------------------------------------------------------
def test_the_journal_appends_one_json_line_per_event_when_set(tmp_path, monkeypatch):
    monkeypatch.delenv("AIFPAPER_JOURNAL", raising=False)
    journal.note("diverged", trial=1)  # not set: nothing written anywhere
    f = tmp_path / "j.jsonl"
    assert journal.read(str(f)) == []
    monkeypatch.setenv("AIFPAPER_JOURNAL", str(f))
    journal.note("diverged", trial=1, where=tmp_path)
    journal.note("failed", error="boom")
    f.write_text(f.read_text() + "\n  \n")
    assert journal.read(str(f)) == [{"kind": "diverged", "trial": 1, "where": str(tmp_path)},
                                    {"kind": "failed", "error": "boom"}]  # fmt: skip
    assert len(f.read_text().splitlines()) == 4


@pytest.mark.parametrize("enabled, env, disable", [(True, None, None), (True, "1", None), (True, "0", True),
                                                   (False, None, True)])  # fmt: skip
def test_a_bar_is_off_when_asked_and_left_to_tqdm_otherwise(monkeypatch, enabled, env, disable):
    seen = []
    monkeypatch.setattr(progress, "tqdm", lambda it, **kw: seen.append((it, kw)) or "bar")
    if env is None:
        monkeypatch.delenv(progress.ENV, raising=False)
    else:
        monkeypatch.setenv(progress.ENV, env)
    assert progress.bar([1, 2], enabled, desc="d", total=2) == "bar"
    assert seen == [([1, 2], {"disable": disable, "mininterval": 1.0, "desc": "d", "total": 2})]


class FakeLibc:
    def __init__(self, accept=True):
        self.calls, self.accept = [], accept

        def mallopt(param, value):
            self.calls.append((param, value))
            return 1 if self.accept else 0

        self.mallopt = mallopt


@pytest.mark.parametrize("accept", [True, False])
def test_settle_raises_both_malloc_thresholds_once(monkeypatch, accept):
    libc = FakeLibc(accept)
    monkeypatch.setattr(allocator, "_state", {})
    monkeypatch.setattr(allocator.sys, "platform", "linux")
    monkeypatch.delenv(allocator.ENV, raising=False)
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda name: libc)
    assert allocator.settle() is accept and allocator.settle() is accept
    assert libc.calls == ([(-3, 32 * 2**20), (-1, 256 * 2**20)] if accept else [(-3, 32 * 2**20)])


def test_settle_does_nothing_when_turned_off_or_not_on_glibc(monkeypatch):
    libc = FakeLibc()
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda name: libc)
    monkeypatch.setattr(allocator, "_state", {})
    monkeypatch.setenv(allocator.ENV, "0")
    assert allocator.settle() is False and libc.calls == []
    monkeypatch.setattr(allocator, "_state", {})
    monkeypatch.delenv(allocator.ENV)
    monkeypatch.setattr(allocator.sys, "platform", "darwin")
    assert allocator.settle() is False and libc.calls == []

    def no_libc(name):
        raise OSError("no such library")

    monkeypatch.setattr(allocator, "_state", {})
    monkeypatch.setattr(allocator.sys, "platform", "linux")
    monkeypatch.setattr(allocator.ctypes, "CDLL", no_libc)
    assert allocator.settle() is False


def test_post_save_gives_up_on_a_git_that_hangs(tmp_path, monkeypatch):
    def hangs(cmd, timeout=None, **kw):
        if timeout is None or timeout > 60:
            pytest.fail(f"git run without a bound on its time: {cmd}")
        raise subprocess.TimeoutExpired(cmd, timeout)

    monkeypatch.setattr(nbstrip.subprocess, "run", hangs)
    assert nbstrip.post_save({"type": "notebook"}, str(tmp_path / "a.ipynb")) is None  # never raised into the save


def test_an_entry_removed_by_another_process_meanwhile_is_no_error(tmp_path):
    f = tmp_path / "e.json"
    cache.write_json(f, "k", {"a": 1})

    def removed_meanwhile(data):  # another run recomputing the same cell got there first
        f.unlink()
        return "stale"

    with pytest.warns(UserWarning, match=r"is implausible \(stale\); removed it, recomputing$"):
        assert cache.read_json(f, "k", check=removed_meanwhile) is None


# -- nbstrip.refresh and nbstrip.restore, in this process (the lab tests run them through make) --------------
FILTER = (  # an output stripper of its own, so that git never runs the (maybe mutated) module as a script
    "import json, sys; nb = json.load(sys.stdin); "
    "[c.update(outputs=[], execution_count=None) for c in nb['cells'] if c['cell_type'] == 'code']; "
    "sys.stdout.write(json.dumps(nb, indent=1) + chr(10))"
)
GIT = {"GIT_CONFIG_NOSYSTEM": "1", "GIT_CONFIG_GLOBAL": os.devnull}
GIT |= {f"GIT_{who}_{what}": v for who in ("AUTHOR", "COMMITTER") for what, v in (("NAME", "t"), ("EMAIL", "t@x.org"))}


def _notebook(outputs: bool, title: str = "# One") -> str:
    out = [{"output_type": "stream", "name": "stdout", "text": ["2\n"]}] if outputs else []
    cell = {"cell_type": "code", "execution_count": 1 if outputs else None, "id": "a", "metadata": {},
            "source": ["1 + 1"], "outputs": out}  # fmt: skip
    md = {"cell_type": "markdown", "id": "b", "metadata": {}, "source": [title]}
    nb = {"cells": [md, cell], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    return json.dumps(nb, indent=1) + "\n"


def _git_repo(path, monkeypatch):
    """A fresh git repository at `path`, with git's user configuration kept out; returns git(*args) -> stdout."""
    for k, v in GIT.items():
        monkeypatch.setenv(k, v)

    def git(*args):
        return subprocess.run(["git", *args], cwd=path, capture_output=True, text=True, check=True).stdout

    git("init", "-q")
    return git


@pytest.fixture
def lab_repo(tmp_path, monkeypatch):
    git = _git_repo(tmp_path, monkeypatch)
    git("config", "filter.strip.clean", f'{sys.executable} -c "{FILTER}"')
    git("config", "filter.strip.required", "true")
    (tmp_path / ".gitattributes").write_text("*.ipynb filter=strip\n")
    for name in ("ran.ipynb", "edited.ipynb"):
        (tmp_path / name).write_text(_notebook(False))
    git("add", ".")
    git("commit", "-q", "-m", "notebooks")
    return tmp_path, git


def test_refresh_records_only_a_notebook_git_lists_without_a_change(lab_repo):
    repo, git = lab_repo
    ran, edited = repo / "ran.ipynb", repo / "edited.ipynb"
    ran.write_text(_notebook(True))  # run in place: outputs, the same stripped form
    edited.write_text(_notebook(True, "# Two"))  # a real change
    assert git("status", "--porcelain") == " M edited.ipynb\n M ran.ipynb\n"
    assert nbstrip.refresh([ran, edited]) == [str(ran)]
    assert git("status", "--porcelain") == " M edited.ipynb\n" and git("diff", "--cached", "--name-only") == ""
    assert nbstrip.refresh([ran, edited]) == []  # ran is clean now: nothing to record
    assert nbstrip.refresh([repo / "untracked.ipynb"]) == []


def test_restore_writes_back_the_committed_form(lab_repo):
    repo, git = lab_repo
    ran = repo / "ran.ipynb"
    committed = git("show", "HEAD:ran.ipynb")
    ran.write_text(_notebook(True, "# Two"))
    assert nbstrip.restore([ran]) == [str(ran)]
    assert ran.read_text() == committed and git("status", "--porcelain") == ""
    with pytest.raises(RuntimeError, match="not a notebook git tracks"):
        nbstrip.restore([repo / "untracked.ipynb"])


SMUDGE = "import sys; sys.stdout.write(sys.stdin.read().replace('# One', '# One, smudged'))"


def test_restore_runs_the_filters_own_smudge_side_where_it_has_one(lab_repo):
    repo, git = lab_repo
    git("config", "filter.strip.smudge", f'{sys.executable} -c "{SMUDGE}"')
    ran = repo / "ran.ipynb"
    ran.write_text(_notebook(True, "# Two"))
    assert nbstrip.restore([ran]) == [str(ran)]
    assert ran.read_text() == git("show", "HEAD:ran.ipynb").replace("# One", "# One, smudged")  # not `cat`


def test_restore_without_a_filter_restores_too(tmp_path, monkeypatch):
    git = _git_repo(tmp_path, monkeypatch)
    nb = tmp_path / "plain.ipynb"
    nb.write_text(_notebook(False))
    git("add", ".")
    git("commit", "-q", "-m", "a notebook, no filter")
    assert git("check-attr", "filter", "plain.ipynb").rstrip().endswith(": unspecified")
    nb.write_text(_notebook(True, "# Two"))
    assert nbstrip.restore([nb]) == [str(nb)]
    assert nb.read_text() == git("show", "HEAD:plain.ipynb") and git("status", "--porcelain") == ""


def test_restore_moves_the_time_so_git_sees_a_file_with_its_recorded_size_and_time(lab_repo):
    # with ctime and inode ignored, git takes a file of the recorded size and mtime for the recorded one;
    # restore moves the mtime first, so even such a file is written back
    repo, git = lab_repo
    git("config", "core.trustctime", "false")
    git("config", "core.checkStat", "minimal")
    ran = repo / "ran.ipynb"
    committed = git("show", "HEAD:ran.ipynb")
    old = ran.stat().st_mtime_ns - 100 * 1_000_000_000  # well before the index was written: not racily clean
    os.utime(ran, ns=(old, old))
    git("update-index", "--refresh")  # the index records that time
    ran.write_text(committed.replace("# One", "# Six"))  # the same size
    os.utime(ran, ns=(old, old))
    assert git("status", "--porcelain") == ""  # git does not see the change
    assert nbstrip.restore([ran]) == [str(ran)]
    assert ran.read_text() == committed


def test_restore_goes_on_past_an_untracked_path_and_names_it(lab_repo):
    repo, git = lab_repo
    ran = repo / "ran.ipynb"
    ran.write_text(_notebook(True, "# Two"))
    lost = repo / "untracked.ipynb"
    with pytest.raises(RuntimeError) as err:
        nbstrip.restore([lost, ran])
    assert str(err.value) == f"nbstrip: git could not restore {lost} (not a notebook git tracks)"
    assert ran.read_text() == git("show", "HEAD:ran.ipynb")  # the tracked one after it was restored


def test_restore_names_what_git_could_not_write(lab_repo):
    repo, git = lab_repo
    ran, edited = repo / "ran.ipynb", repo / "edited.ipynb"
    ran.write_text(_notebook(True, "# Two"))
    (repo / ".git" / "index.lock").write_text("")  # another git at work: checkout cannot take the index
    with pytest.raises(RuntimeError, match=rf"^nbstrip: git could not restore {re.escape(str(ran))}$"):
        nbstrip.restore([ran])
    (repo / ".git" / "index.lock").unlink()
    a, b = repo / "a.ipynb", repo / "b.ipynb"
    with pytest.raises(RuntimeError) as err:
        nbstrip.restore([a, edited, b])
    why = "(not a notebook git tracks)"
    assert str(err.value) == f"nbstrip: git could not restore {a} {why}, {b} {why}"


def test_reals_takes_a_single_number():
    assert checks.reals("Spec", "xs", [2.5]) == (2.5,)
    assert checks.reals("Spec", "xs", (1, 2.0), n=2) == (1.0, 2.0)
    with pytest.raises(ValueError, match="Spec.xs = \\[\\] is outside the valid range"):
        checks.reals("Spec", "xs", [])


# -- vae/files.py: focus files, save_focus's card, write_manifest's messages, history/recon, build_focus_sets -------
def _files_bundle(tmp_path, vae, focus, history=None, name="m"):
    """A bundle of the session's tiny VAE under tmp_path: its folder."""
    folder = tmp_path / name
    V.save_vae(vae, folder, {"note": "mutants"}, history=history, focus=focus)
    return folder


def test_a_bundle_may_be_written_where_no_folder_exists_yet(tmp_path, tiny_vae, tiny_focus):
    # check_target: "a new folder" is a valid target, and `--out build/exp.pt` may name a build/ not made yet
    folder = tmp_path / "not" / "made" / "yet" / "m"
    card = V.save_vae(tiny_vae, folder.with_suffix(".pt"), {"note": "nested"}, focus=tiny_focus)
    assert V.verify(folder) == card and card["note"] == "nested"
    assert sorted(p.name for p in folder.iterdir()) == [
        "card.json",
        "focus_0.csv",
        "focus_1.csv",
        "manifest.json",
        "model.pt",
    ]


def test_a_bundle_is_filled_in_a_hidden_folder_beside_it_and_gets_the_umasks_mode(tmp_path, tiny_vae, monkeypatch):
    # the members go into .<name>.tmp-<random> beside the bundle (one file system for the rename; git ignores
    # data/.*.tmp-*), and the bundle folder ends up as mkdir would make it, not with mkdtemp's 0o700
    seen = []
    real = V.files.save_checkpoint

    def spy(vae, path):
        seen.append(Path(path).parent)
        real(vae, path)

    monkeypatch.setattr(V.files, "save_checkpoint", spy)
    folder = tmp_path / "m"
    old = os.umask(0o027)
    try:
        for _ in range(2):  # a new bundle, then one replacing it
            V.save_vae(tiny_vae, folder, {})
            assert stat.S_IMODE(folder.stat().st_mode) == 0o750
    finally:
        os.umask(old)
    for tmp in seen:
        assert tmp.parent == tmp_path and tmp.name.startswith(".m.tmp-") and not tmp.exists()
    assert len(seen) == 2 and sorted(p.name for p in tmp_path.iterdir()) == ["m"]
    V.verify(folder)


@pytest.mark.parametrize("error", [OSError("disk gone"), KeyboardInterrupt()])
@pytest.mark.parametrize("replace", [False, True])
def test_a_failed_rename_onto_the_bundle_leaves_it_as_it_was(
    tmp_path, tiny_vae, tiny_focus, monkeypatch, error, replace
):
    # _commit: on any exception the temporary folder is removed and the bundle is unchanged (the previous one is
    # moved back if it had been moved aside, and a new one never appears)
    folder = tmp_path / "m"
    if replace:
        V.save_vae(tiny_vae, folder, {"note": "previous"}, focus=tiny_focus)
        before = V.verify(folder)
    real = os.rename

    def rename(src, dst):
        if Path(src).name.startswith(".m.tmp-"):
            raise error
        real(src, dst)

    monkeypatch.setattr(V.files.os, "rename", rename)
    with pytest.raises(type(error)):
        V.save_vae(tiny_vae, folder, {"note": "next"})
    monkeypatch.undo()
    if replace:
        assert V.verify(folder) == before and len(V.load_focus(folder)) == 2
        assert sorted(p.name for p in tmp_path.iterdir()) == ["m"]
    else:
        assert sorted(tmp_path.iterdir()) == []


def test_a_leftover_previous_bundle_neither_blocks_a_new_write_nor_is_deleted_by_it(tmp_path, tiny_vae, monkeypatch):
    # a kill after the rename but before the previous bundle is deleted leaves it at .m.old-<...> (which
    # read_card's message points at); later writes of m go on and leave it for its owner
    folder = tmp_path / "m"
    V.save_vae(tiny_vae, folder, {"note": "first"})
    real = V.files.shutil.rmtree

    def rmtree(path, *a, **k):
        if Path(path).name.startswith(".m.old-"):
            raise KeyboardInterrupt
        real(path, *a, **k)

    monkeypatch.setattr(V.files.shutil, "rmtree", rmtree)
    with pytest.raises(KeyboardInterrupt):
        V.save_vae(tiny_vae, folder, {"note": "second"})
    monkeypatch.undo()
    (left,) = [p for p in tmp_path.iterdir() if p.name != "m"]
    assert left.name.startswith(".m.old-") and V.verify(left)["note"] == "first"
    assert V.verify(folder)["note"] == "second"
    for note in ("third", "fourth"):
        V.save_vae(tiny_vae, folder, {"note": note})
        assert V.verify(folder)["note"] == note
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["m", left.name])
    assert V.verify(left)["note"] == "first"


def test_the_card_names_the_latents_and_conventions_and_a_wrong_focus_count_is_refused(tmp_path, tiny_vae, tiny_focus):
    # the package's layout: (u, v) of object 0, then of object 1, ..., then the free latents
    cfg = tiny_vae.config
    assert (cfg.n_objects, cfg.n_free) == (2, 2)
    card = V.save_vae(tiny_vae, tmp_path / "m", {}, focus=tiny_focus)
    assert card["latent_layout"] == ["obj0_u", "obj0_v", "obj1_u", "obj1_v", "free0", "free1"]
    assert V.verify(tmp_path / "m")["latent_layout"] == card["latent_layout"]
    # each card states the conventions (docs/decisions.md), in the words of the shipped cards
    shipped = V.read_card()
    for key in ("latent_units", "encoder_variance", "decoder_output"):
        assert card[key] == shipped[key], key
    assert "z = px / 16 - 1" in card["latent_units"] and "std = exp(logvar / 2)" in card["encoder_variance"]
    with pytest.raises(ValueError, match=r"^save_vae: 3 focus sets for a model of 2 objects$"):
        V.save_vae(tiny_vae, tmp_path / "n", {}, focus=[*tiny_focus, tiny_focus[0]])
    assert not (tmp_path / "n").exists()


def test_the_card_records_a_training_runs_numerics_and_no_caller_overrides_them(tmp_path, tiny_vae):
    # a training run decodes by autograd, and its frames are pybullet's (dataset.collect); generated fields win
    card = V.save_vae(tiny_vae, tmp_path / "m", {})
    assert card["numerics"]["decoder"] == "autograd (training)" and card["numerics"]["renderer"] == "pybullet"
    given = {**card["numerics"], "decoder": "fused", "renderer": "tiny"}
    assert V.save_vae(tiny_vae, tmp_path / "n", {"numerics": given})["numerics"] == card["numerics"]
    assert V.verify(tmp_path / "n")["numerics"] == card["numerics"]


def test_focus_sets_given_as_arrays_are_written_and_read_back(tmp_path, tiny_vae, tiny_focus):
    # _write_focus takes a tensor or anything array-like (it converts what has no .numpy())
    arrays = [s.numpy().astype(np.float64) for s in tiny_focus]
    folder = _files_bundle(tmp_path, tiny_vae, arrays)
    for got, want in zip(V.load_focus(folder), tiny_focus):
        assert got.dtype == torch.float32 and got.shape == want.shape
        torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-7)


def _refused_focus(k: int, n: int, L: int) -> str:
    """The message refusing focus set k of n rows for a model of latent size L, as a pattern."""
    return rf"^focus set {k} has shape \({n}, {L}\): need \(N >= 1, {L}\) floats$"


def test_a_focus_set_of_one_row_is_kept_and_an_empty_one_refused(tmp_path, tiny_vae, tiny_focus):
    L = tiny_vae.latent_dim
    one = [tiny_focus[0][:1], tiny_focus[1]]
    folder = _files_bundle(tmp_path, tiny_vae, one)
    assert V.verify(folder)["focus"]["counts"] == [1, 40]
    loaded = V.load_focus(folder)
    assert loaded[0].shape == (1, L)
    torch.testing.assert_close(loaded[0], one[0], rtol=1e-6, atol=1e-7)
    empty = [tiny_focus[0], torch.zeros(0, L)]
    with pytest.raises(ValueError, match=_refused_focus(1, 0, L)):
        V.save_vae(tiny_vae, tmp_path / "e", {}, focus=empty)
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize(
    "bad, why", [(float("nan"), "not finite"), (float("inf"), "not finite"), (1e39, "beyond float32's range")]
)  # 1e39 would read back as inf
def test_a_focus_set_with_a_value_no_float32_holds_is_refused(tmp_path, tiny_vae, tiny_focus, bad, why):
    s = tiny_focus[0].numpy().astype(np.float64)
    s[3, 2] = bad
    with pytest.raises(ValueError, match=rf"^focus set 0 holds values .*{why}"):
        V.save_vae(tiny_vae, tmp_path / "n", {}, focus=[s, tiny_focus[1]])
    assert not (tmp_path / "n").exists()


def test_focus_sets_rewritten_unchanged_keep_the_shipped_bytes_and_hashes(tmp_path):
    # the shipped focus files were written by this writer: saving the sets they hold again gives the same files
    import shutil

    shutil.copytree(V.DEFAULT_BUNDLE, tmp_path / "b")
    before = V.verify(tmp_path / "b")
    card = V.save_focus(V.load_focus(tmp_path / "b"), before["focus"]["radius_px"], tmp_path / "b")
    for name in before["focus"]["files"]:
        assert (tmp_path / "b" / name).read_bytes() == (V.DEFAULT_BUNDLE / name).read_bytes(), name
    assert card["members"] == before["members"]
    assert card["focus"] == before["focus"]


def test_save_focus_writes_the_files_radii_counts_and_selection_into_the_card(tmp_path, tiny_vae, tiny_focus):
    folder = _files_bundle(tmp_path, tiny_vae, tiny_focus)
    sets = [tiny_focus[0][:5], tiny_focus[1][:9]]
    card = V.save_focus(sets, [2, 3.5], folder)
    want = {
        "files": ["focus_0.csv", "focus_1.csv"],
        "radius_px": [2.0, 3.5],
        "counts": [5, 9],
        "selection": V.files.FOCUS_SELECTION,
    }
    assert card["focus"] == want and V.verify(folder)["focus"] == want
    assert [len(s) for s in V.load_focus(folder)] == [5, 9]
    card = V.save_focus(sets, [2, 3.5], folder, selection="the 5 and 9 frames nearest the centre")
    assert V.verify(folder)["focus"] == {**want, "selection": "the 5 and 9 frames nearest the centre"} == card["focus"]


def test_write_manifest_messages(tmp_path, tiny_vae, tiny_focus):
    (tmp_path / "old.pt").write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match=r"old\.pt is a single-file checkpoint of the earlier layout"):
        V.files.write_manifest(tmp_path / "old.pt")

    folder = _files_bundle(tmp_path, tiny_vae, tiny_focus)
    m = folder / "manifest.json"
    m.write_text("{")
    with pytest.raises(ValueError) as err:
        V.files.write_manifest(folder)
    assert str(err.value).startswith(f"write_manifest: {m} exists and fails (manifest {m} is unreadable")
    assert str(err.value).endswith("; delete it first only if you vouch for the bundle's files as they are now")

    m.unlink()
    f = folder / "focus_0.csv"
    f.write_text(f.read_text() + "0,0,0,0,0,0\n")  # a file the card does not vouch for
    with pytest.raises(ValueError, match=r"focus_0\.csv has SHA-256 .*, but its card card\.json expects") as err:
        V.files.write_manifest(folder)
    assert "(the file is truncated, corrupt, edited or from another training run); regenerate it" in str(err.value)
    assert not m.exists()

    card = json.loads((folder / "card.json").read_text())
    del card["members"]
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(ValueError, match=r"^model card .*/m/card\.json lists no member hashes \(written by an earlier"):
        V.files.write_manifest(folder)
    assert not m.exists()


def test_a_bundle_without_history_or_reconstructions_says_so(tmp_path, tiny_vae):
    folder = _files_bundle(tmp_path, tiny_vae, None)
    d = re.escape(str(folder))
    with pytest.raises(FileNotFoundError, match=rf"^VAE bundle {d} holds no history\.json; regenerate it"):
        V.read_history(folder)
    with pytest.raises(FileNotFoundError, match=rf"^VAE bundle {d} holds no recon\.npz; regenerate it"):
        V.read_recon(folder)
    folder = _files_bundle(tmp_path, tiny_vae, None, history={"epochs": [{"epoch": 1}]}, name="h")
    assert V.read_history(folder) == {"epochs": [{"epoch": 1}]}
    with pytest.raises(FileNotFoundError, match=rf"^VAE bundle {re.escape(str(folder))} holds no recon\.npz;"):
        V.read_recon(folder)


def test_read_recon_gives_back_the_bundles_own_reconstructions(tmp_path, tiny_vae):
    rng = np.random.default_rng(5)
    frames = {e: rng.integers(0, 256, (2, 3, 32, 32), dtype=np.uint8) for e in (1, 4)}
    truth = rng.integers(0, 256, (2, 3, 32, 32), dtype=np.uint8)
    history = {"epochs": [{"epoch": 1}, {"epoch": 4}], "recon": frames, "recon_truth": truth}
    folder = _files_bundle(tmp_path, tiny_vae, None, history=history)
    got = V.read_recon(folder)
    assert sorted(got) == ["epoch_1", "epoch_4", "truth"]
    for e, a in frames.items():
        assert got[f"epoch_{e}"].dtype == np.uint8 and np.array_equal(got[f"epoch_{e}"], a)
    assert np.array_equal(got["truth"], truth)
    assert V.read_history(folder) == {"epochs": [{"epoch": 1}, {"epoch": 4}]}  # the arrays live in recon.npz


def _frame_set(n: int, K: int, step: float):
    """n blank frames whose object k is step * i px right of the image centre in frame i (i = 0 .. n-1)."""
    from aifpaper.dataset import FrameSet

    proj = np.zeros((n, K, 2), np.float32)
    proj[:, :, 0] = 16 + step * np.arange(n, dtype=np.float32)[:, None]
    proj[:, :, 1] = 16
    return FrameSet(
        np.zeros((n, 3, 32, 32), np.uint8), proj, np.zeros((n, 2), np.float32), np.ones((n, K), bool),
        np.zeros((n, K, 3), np.float32),
    )  # fmt: skip


def test_build_focus_sets_targets_500_frames_by_default(tiny_vae):
    frames = _frame_set(600, 2, 0.03125)  # distances 0, 1/32, ..., exact in float32
    sets, radii = V.build_focus_sets(tiny_vae, frames, max_fraction=1.0)
    assert [len(s) for s in sets] == [500, 500]
    assert radii == [499 / 32, 499 / 32]  # the 500th smallest distance
    sets, radii = V.build_focus_sets(tiny_vae, frames)  # the cap: ceil(0.1 * 600) = 60 frames
    assert [len(s) for s in sets] == [60, 60] and radii == [59 / 32, 59 / 32]
    sets, radii = V.build_focus_sets(tiny_vae, _frame_set(20, 2, 1.0), max_fraction=0.05)  # ceil(0.05 * 20) = 1
    assert [len(s) for s in sets] == [1, 1] and radii == [0.0, 0.0]  # the frame at the centre alone


@pytest.mark.parametrize("fraction", [0, 0.0, -0.1, 1.5, 2])
def test_build_focus_sets_refuses_a_fraction_outside_0_to_1(tiny_vae, fraction):
    with pytest.raises(ValueError, match=rf"^build_focus_sets: max_fraction = {fraction!r} is outside \(0, 1\]$"):
        V.build_focus_sets(tiny_vae, _frame_set(20, 2, 1.0), max_fraction=fraction)
    sets, _ = V.build_focus_sets(tiny_vae, _frame_set(20, 2, 1.0), target_count=5, max_fraction=1)
    assert [len(s) for s in sets] == [5, 5]


def test_a_members_sha256_is_that_of_all_its_bytes_across_read_chunks(tmp_path):
    # _sha256 reads a member 1 MiB at a time until read() gives b"": a file of 2.5 MiB spans three reads
    data = np.random.default_rng(3).integers(0, 256, 5 << 19, dtype=np.uint8).tobytes()
    (tmp_path / "m.bin").write_bytes(data)
    assert V.files._sha256(tmp_path / "m.bin") == hashlib.sha256(data).hexdigest()
    (tmp_path / "e.bin").write_bytes(b"")
    assert V.files._sha256(tmp_path / "e.bin") == hashlib.sha256(b"").hexdigest()

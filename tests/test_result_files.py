"""The result files and the ecosystem's conventions: what pandas and numpy read, the documented npz keys, the
schema version, ``Trajectory.to_pandas``, tqdm as the progress bar and the SPDX licence.

The CSV checks read the file with pandas and numpy themselves (not with the
toolkit's reader) and compare with the trajectory in memory; the key checks
compare every written key with the README's "Result files" tables.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import aftc_sym as A
from codegen import BatchResult
from codegen.cli import main

pd = pytest.importorskip("pandas")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs():
    hps = A.simulate(A.paper_closed_loop(), t_final=0.02, dt=1e-3)
    arm = A.simulate(A.build_model("arm2").with_reference(A.SetPoint(value=(0.1, -0.2), n=2)), t_final=0.01,
                     dt=1e-3)
    lqr = A.simulate(A.build_model("hps", controller="lqr"), t_final=0.01, dt=1e-3)
    return {"hps": hps, "arm2 tracking": arm, "lqr": lqr}


def _documented(section: str) -> list:
    """The keys of one "Result files" table of the README, as regular expressions."""
    text = (REPO / "README.md").read_text()
    start = text.index("## Result files")
    part = text[start:text.index("\n## ", start + 1)]
    part = part[part.index(section):] + "\n\n"
    i = part.index("| key |")
    table = part[i:part.index("\n\n", i)]
    keys = []
    for row in table.splitlines()[2:]:
        first = row.split("|")[1]
        for k in re.findall(r"`([^`]+)`", first):
            keys.append(re.compile("^" + re.sub(r"<[a-z]+>", "[a-z0-9_]+", re.escape(k).replace(r"\<", "<")
                                                .replace(r"\>", ">")) + "$"))
    return keys


def _undocumented(files, section) -> list:
    pats = _documented(section)
    return [k for k in files if not any(p.match(k) for p in pats)]


@pytest.mark.parametrize("name", ["hps", "arm2 tracking", "lqr"])
def test_pandas_and_numpy_read_the_csv_header_as_the_header(runs, name, tmp_path):
    tr = runs[name]
    path = tr.save(tmp_path / "run.csv")
    want = tr.as_table()
    df = pd.read_csv(path, comment="#")
    assert list(df.columns) == tr.columns()
    np.testing.assert_array_equal(df.to_numpy(), want)          # repr() of every float: exact
    a = np.genfromtxt(path, delimiter=",", comments="#", names=True)
    assert a.dtype.names == tuple(tr.columns())
    np.testing.assert_array_equal(np.column_stack([a[c] for c in a.dtype.names]), want)
    # and the toolkit's own reader, metadata included
    back = A.Trajectory.load(path)
    np.testing.assert_array_equal(back.as_table(), want)
    assert back.info["model"] == tr.info["model"] and back.columns() == tr.columns()


def test_the_earlier_csv_layout_fails_numpy_and_still_loads(runs, tmp_path):
    # the layout before the schema was versioned: the JSON line first. numpy takes it for the names -- the
    # failure the header-first layout removes -- and the toolkit still reads such files.
    tr = runs["hps"]
    new = tr.save(tmp_path / "new.csv").read_text().splitlines()
    header, note, meta, rows = new[0], new[1], new[2], new[3:]
    assert note.startswith("# aftc trajectory") and meta.startswith("# {")
    old = tmp_path / "old.csv"
    old.write_text("\n".join([meta, header, *rows]) + "\n")
    try:
        names = np.genfromtxt(old, delimiter=",", comments="#", names=True).dtype.names
    except ValueError:                  # the JSON's commas make more names than the rows have values
        names = None
    assert names != tuple(tr.columns())
    np.testing.assert_array_equal(A.Trajectory.load(old).as_table(), tr.as_table())


def test_to_pandas_is_the_csv_table(runs, tmp_path, monkeypatch):
    tr = runs["arm2 tracking"]
    df = tr.to_pandas()
    pd.testing.assert_frame_equal(df, pd.read_csv(tr.save(tmp_path / "r.csv"), comment="#"))
    assert df.attrs["meta"]["tracking"] is True and df.attrs["meta"]["schema"] == "aftc.trajectory"
    assert list(df.columns[-6:]) == ["r_0", "r_1", "rd_0", "rd_1", "rdd_0", "rdd_1"]
    monkeypatch.setitem(sys.modules, "pandas", None)          # pandas not installed
    with pytest.raises(ImportError, match=r"to_pandas needs pandas.*pip install pandas"):
        tr.to_pandas()


def test_trajectory_npz_keys_are_documented_and_versioned(runs, tmp_path):
    for name, tr in runs.items():
        path = tr.save(tmp_path / f"{name.replace(' ', '_')}.npz")
        with np.load(path) as d:
            files = set(d.files)
            meta = json.loads(str(d["meta"]))
        assert _undocumented(files, "### simulate") == [], name
        assert {"t", "x", "u", "s", "meta"} <= files
        assert meta["schema"] == "aftc.trajectory" and meta["schema_version"] == 1
    # the AFTC law's blocks are xc_z and xc_b_hat; LQR has none; tracking adds ref
    with np.load(runs["hps"].save(tmp_path / "h.npz")) as d:
        assert {"xc_z", "xc_b_hat"} <= set(d.files) and d["xc_b_hat"].shape == (21, 2)
    with np.load(runs["lqr"].save(tmp_path / "l.npz")) as d:
        assert not [k for k in d.files if k.startswith("xc_")]
    with np.load(runs["arm2 tracking"].save(tmp_path / "a.npz")) as d:
        assert d["ref"].shape == (11, 6)
    # a planted key the README does not list is caught
    assert _undocumented({"t", "b_hat"}, "### simulate") == ["b_hat"]


def test_a_newer_schema_is_refused_with_its_version(runs, tmp_path):
    tr = runs["hps"]
    path = tr.save(tmp_path / "r.npz")
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    meta = json.loads(str(arrays["meta"]))
    np.savez(tmp_path / "newer.npz", **{**arrays, "meta": json.dumps({**meta, "schema_version": 2})})
    with pytest.raises(A.ParameterError, match=r"schema_version of an aftc.trajectory file must be <= 1.*got 2"):
        A.Trajectory.load(tmp_path / "newer.npz")
    np.savez(tmp_path / "other.npz", **{**arrays, "meta": json.dumps({**meta, "schema": "aftc.batch"})})
    with pytest.raises(A.ParameterError, match="expected an aftc.trajectory file, got schema 'aftc.batch'"):
        A.Trajectory.load(tmp_path / "other.npz")
    text = tr.save(tmp_path / "r.csv").read_text().replace('"schema_version": 1', '"schema_version": 7')
    (tmp_path / "newer.csv").write_text(text)
    with pytest.raises(A.ParameterError, match="got 7"):
        A.Trajectory.load(tmp_path / "newer.csv")


def test_batch_npz_keys_are_documented_and_versioned(tmp_path, capsys):
    out = tmp_path / "b.npz"
    assert main(["batch", "--n", "16", "--t-final", "0.05", "--out", str(out), "--no-progress"]) == 0
    with np.load(out) as d:
        files = set(d.files)
        meta = json.loads(str(d["meta"]))
        arrays = {k: d[k] for k in d.files}
    assert _undocumented(files, "### batch") == []
    assert {"x0", "x_final", "settle_time", "finite", "b_hat_final", "xc_final_z", "options"} <= files
    assert meta == {"schema": "aftc.batch", "schema_version": 1}
    res = BatchResult.load(out)
    np.testing.assert_array_equal(res.x_final, arrays["x_final"])
    np.savez(tmp_path / "newer.npz", **{**arrays, "meta": json.dumps({**meta, "schema_version": 3})})
    with pytest.raises(A.ParameterError, match="got 3"):
        BatchResult.load(tmp_path / "newer.npz")
    del arrays["meta"]                      # written before versions were recorded: still read
    np.savez(tmp_path / "old.npz", **arrays)
    np.testing.assert_array_equal(BatchResult.load(tmp_path / "old.npz").settle_time, res.settle_time)


def test_montecarlo_npz_keys_are_documented_and_versioned(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--controllers", "aftc,lqr", "--n", "16", "--t-final", "0.5", "--chunk", "16",
                 "--param-spread", "h=0.1", "--out", str(out), "--no-progress", "--no-figures", "--quiet"]) == 0
    with np.load(out / "trajectories.npz") as d:
        files = set(d.files)
        meta = json.loads(str(d["meta"]))
    assert _undocumented(files, "### montecarlo") == []
    assert {"x0", "controllers", "scales", "param_h", "settle_time", "b_hat_final"} <= files
    assert meta["schema"] == "aftc.montecarlo" and meta["schema_version"] == 1
    assert meta["settings"] == json.loads((out / "montecarlo.json").read_text())["settings"]
    # the sampled mode's own keys are documented too
    out = tmp_path / "mcs"
    assert main(["montecarlo", "--controllers", "aftc", "--n", "16", "--t-final", "0.5", "--chunk", "16",
                 "--sampled", "1e-3", "--switch", "implicit", "--out", str(out), "--no-progress", "--no-figures",
                 "--quiet"]) == 0
    with np.load(out / "trajectories.npz") as d:
        files = set(d.files)
        assert json.loads(str(d["meta"]))["settings"]["sampled"]["switch"] == "implicit"
    assert {"chatter_index", "refused"} <= files and _undocumented(files, "### montecarlo") == []


def test_tqdm_is_the_progress_bar():
    import io

    tomllib = pytest.importorskip("tomllib")

    from tqdm import tqdm

    from codegen import _progress

    bar = _progress.progress_bar(3, desc="x", stream=io.StringIO())
    assert isinstance(bar, tqdm)
    bar.close()
    assert [n for n in vars(_progress) if isinstance(getattr(_progress, n), type)] == []   # no hand-written bar
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.startswith("tqdm") for d in deps)


def test_the_licence_is_an_spdx_expression():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (REPO / "LICENSE").read_text().startswith("MIT License")

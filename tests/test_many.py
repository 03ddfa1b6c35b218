"""``fitkit.fit_many`` / ``fitkit fit-many``: a material library fitted file by file, one model per file and a
results table, a corrupted or missing file failing alone, and a second run resuming."""

import csv
import json
import pathlib
import shutil

import numpy as np
import pytest

import fitkit
from tests.helpers import gonio_directions

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data"


def _library(tmp_path):
    """Three small CSV measurements (two with the same stem), a truncated one and a missing one."""
    rng = np.random.default_rng(5)
    files = []
    for k, (rho, n) in enumerate([(0.3, 40.0), (0.6, 15.0), (0.2, 80.0)]):
        model = fitkit.Model([fitkit.Lambert(), fitkit.BlinnPhong(n)], np.array([[rho], [0.05 * n / 8]]))
        wi, wo = gonio_directions(rng, 300, width=0.3)
        samples = fitkit.Samples(wi, wo, np.asarray(model(wi, wo)) * (1 + 0.01 * rng.standard_normal((300, 1))))
        folder = tmp_path / ("a" if k < 2 else "b")
        folder.mkdir(exist_ok=True)
        files.append(fitkit.io.write_csv(folder / ("m.csv" if k != 1 else "other.csv"), samples))
    broken = tmp_path / "broken.csv"
    broken.write_text(files[0].read_text()[:400])
    return [str(files[0]), str(files[1]), str(broken), str(files[2]), str(tmp_path / "missing.csv")]


def test_each_file_is_fitted_alone_and_tabled(tmp_path):
    files = _library(tmp_path)
    out = tmp_path / "lib"
    rows = fitkit.fit_many(files, "lambert+blinn", out)
    assert [pathlib.Path(r["file"]).name for r in rows] == ["m.csv", "other.csv", "broken.csv", "m.csv",
                                                             "missing.csv"]
    ok = [r for r in rows if r["result"] != "error"]
    failed = [r for r in rows if r["result"] == "error"]
    assert len(ok) == 3 and all(r["converged"] and r["rel_rmse"] < 0.05 and r["warning"] is None for r in ok)
    assert [pathlib.Path(r["model"]).name for r in ok] == ["m.json", "other.json", "m-2.json"]
    # the failures fail alone, each with its one-line reason naming the file
    assert "broken.csv" in failed[0]["message"] and "line" in failed[0]["message"]
    assert "missing.csv" in failed[1]["message"] and failed[1]["model"] is None
    # each model is the one fit_file writes for that file
    single = fitkit.fit_file(files[1], "lambert+blinn", tmp_path / "single.json")
    np.testing.assert_array_equal(np.asarray(fitkit.load_model(out / "other.json").weights),
                                  np.asarray(fitkit.load_model(tmp_path / "single.json").weights))
    assert single["rel_rmse"] == ok[1]["rel_rmse"]
    # the two tables say the same
    table = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert [t["result"] for t in table] == [r["result"] for r in rows]
    assert fitkit.read_results(out) == rows
    assert float(table[0]["max_albedo"]) == pytest.approx(max(rows[0]["max_albedo"]))


def test_a_second_run_resumes(tmp_path):
    files = _library(tmp_path)
    out = tmp_path / "lib"
    fitkit.fit_many(files, "lambert+blinn", out)
    seen = []
    (out / "other.json").unlink()  # a model lost since: fitted again
    rows = fitkit.fit_many(files, "lambert+blinn", out, on_file=seen.append)
    assert [bool(s.get("skipped")) for s in seen] == [True, False, False, True, False]
    assert (out / "other.json").is_file() and len(rows) == 5
    # other options are another fit; redo fits everything again
    seen.clear()
    rows = fitkit.fit_many(files[:2], "lambert+blinn", out, loss="cosine", on_file=seen.append)
    assert not any(s.get("skipped") for s in seen) and {r["loss"] for r in rows} == {"cosine"}
    assert len(fitkit.read_results(out)) == 7  # the l2 rows are kept beside the cosine ones
    seen.clear()
    fitkit.fit_many(files[:1], "lambert+blinn", out, redo=True, on_file=seen.append)
    assert not seen[0].get("skipped")


def test_bad_arguments_fail_before_any_file(tmp_path):
    files = _library(tmp_path)
    with pytest.raises(ValueError, match="unknown"):
        fitkit.fit_many(files, "lambert+nope", tmp_path / "lib")
    with pytest.raises(ValueError, match=r"fit_many\(loss='l3'\)"):
        fitkit.fit_many(files, "lambert", tmp_path / "lib", loss="l3")
    with pytest.raises(FileNotFoundError, match="parent folder"):
        fitkit.fit_many(files, "lambert", tmp_path / "no" / "lib")
    assert not (tmp_path / "lib").exists()


def test_command_line(tmp_path, capsys):
    from tests.test_cli import run

    files = _library(tmp_path)
    code, out, err = run(capsys, "--json", "fit-many", *files, "-m", "lambert+blinn", "-o", tmp_path / "lib")
    assert code == 1, err
    rows = json.loads(out)
    assert [r["result"] for r in rows].count("error") == 2
    assert err.strip().splitlines()[-1].startswith("fitkit fit-many: error: 2 of 5 files could not be fitted")
    code, out, err = run(capsys, "fit-many", *files[:2], "-m", "lambert+blinn", "-o", tmp_path / "lib")
    assert code == 0 and err.count("already fitted") == 2, err
    code, out, err = run(capsys, "fit-many", files[0], "-m", "lambert+blinn", "-o", files[0])
    assert code == 1 and "must be a folder" in err


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data is not present (the Cornell and RGL files)")
def test_real_files_and_a_corrupted_one(tmp_path):
    """Cornell (spectral, --rgb) and RGL files fit in one library; a truncated copy of a Cornell file fails
    alone with its reader's message in the table."""
    corrupt = tmp_path / "corrupt.brdf"
    shutil.copy(SHARED / "cornell" / "garnet_red.brdf", corrupt)
    with open(corrupt, "r+b") as f:
        f.truncate(5000)
    files = [SHARED / "cornell" / "garnet_red.brdf", SHARED / "cornell" / "krylon_blue.brdf",
             SHARED / "rgl" / "paper_white_rgb.bsdf", corrupt]
    rows = fitkit.fit_many(files, "lambert+blinn", tmp_path / "lib", rgb=True, loss="cosine")
    assert [r["result"] == "error" for r in rows] == [False, False, False, True]
    assert "corrupt.brdf" in rows[3]["message"] and "record" in rows[3]["message"]
    # a fit that converges but explains little says so in the table, as fitkit fit does
    assert any(r["rel_rmse"] >= 0.5 for r in rows[:3])  # lambert+blinn cannot follow the Cornell highlights
    assert all(r["warning"] for r in rows[:3] if r["rel_rmse"] >= 0.5)
    for r in rows[:3]:
        model = fitkit.load_model(r["model"])
        assert model.channels == ("r", "g", "b") and max(r["max_albedo"]) <= 1 + 1e-6

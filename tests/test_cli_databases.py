"""The command line on the field's databases: fit, export and report an RGL, an ASTM and an ALTA file."""

import json
import subprocess

import numpy as np
import pytest

import fitkit
import fitkit.io
from fitkit_cli.main import main

from .conftest import SHARED_DATA

FILES = {
    "rgl": SHARED_DATA / "rgl" / "satin_rosaline_rgb.bsdf",
    "astm": SHARED_DATA / "astm" / "krylon_blue_RGB.astm",
    "alta": SHARED_DATA / "alta" / "retro-gray-tape.dat",
}


@pytest.mark.parametrize("kind", sorted(FILES))
def test_fit_and_export_each_database_format(tmp_path, kind, capsys):
    data = FILES[kind]
    if not data.exists():
        pytest.skip(f"shared data not found at {data} (set FITKIT_SHARED_DATA to the shared/data folder)")
    model, header = tmp_path / "m.json", tmp_path / "m.h"
    argv = ["fit", str(data), "-m", "lambert+blinn", "-o", str(model), "--export", f"c:{header}", "--json"]
    if kind == "rgl":
        argv += ["--report", str(tmp_path / "report")]
    assert main(argv) == 0, capsys.readouterr().err
    out = json.loads(capsys.readouterr().out)
    assert out["result"] == "successful"
    loaded = fitkit.load_model(model)
    channels = ("value",) if kind == "alta" else ("r", "g", "b")
    assert loaded.channels == channels
    albedo = np.asarray(fitkit.max_albedo(loaded).value)
    assert np.all(albedo <= 1 + 1e-6)  # the strict fit conserves energy on real data too
    doc = json.loads(model.read_text())
    assert doc["source"] == str(data)
    # The header compiles (a real C compiler) and evaluates the model it was written from.
    main_c = tmp_path / "main.c"
    main_c.write_text('#include "m.h"\n#include <stdio.h>\nint main(void){float wi[3]={0.5f,0.f,0.8660254f},'
                      'wo[3]={-0.5f,0.f,0.8660254f},f[%d];m_eval(wi,wo,f);for(int c=0;c<%d;++c)printf("%%.6g\\n",f[c]);'
                      'return 0;}\n' % (len(channels), len(channels)))
    subprocess.run(["gcc", "-std=c99", "-O1", "-o", str(tmp_path / "a.out"), str(main_c), "-lm"], check=True,
                   cwd=tmp_path)
    printed = [float(x) for x in subprocess.run([str(tmp_path / "a.out")], check=True, capture_output=True,
                                                text=True).stdout.split()]
    wi = np.array([[0.5, 0.0, 0.8660254]])
    wo = np.array([[-0.5, 0.0, 0.8660254]])
    np.testing.assert_allclose(printed, np.asarray(loaded(wi, wo))[0], rtol=1e-4)
    if kind == "rgl":
        report = json.loads((tmp_path / "report" / "report.json").read_text())
        assert (tmp_path / "report" / "index.html").is_file()
        assert report["n_samples"] == fitkit.io.read(data).n_samples > 5000
        assert report["source"] == str(data)


def test_fit_help_names_every_format_the_readers_detect(capsys):
    import fitkit_cli._commands as commands

    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    shown = capsys.readouterr().out
    for name, (_, _, extensions, _) in fitkit.io.FORMATS.items():
        assert ("csv/tsv" if name == "csv" else extensions[0]) in commands._READ_FORMATS.lower(), name
    assert "RGL" in shown and "ALTA" in shown


def test_an_rgb_model_remembers_the_conversion_of_spectral_data(tmp_path):
    """``fitkit report MODEL --data SPECTRAL`` without ``--rgb``: an RGB model's data are converted as its fit's were."""
    import data_synth

    s = data_synth.synthesize("plastic", "cosine:n=40", seed=1)
    path = fitkit.io.write_cornell(tmp_path / "a.brdf", s, wavelengths=(450.0, 550.0, 650.0))
    rgb_model = fitkit.Model([fitkit.Lambert()], np.array([[0.2, 0.3, 0.4]]), channels=("r", "g", "b"))
    band_model = fitkit.Model([fitkit.Lambert()], np.array([[0.2, 0.3, 0.4]]), channels=("450nm", "550nm", "650nm"))
    converted = fitkit.read_samples(path, like=rgb_model)
    assert converted.channels == ("r", "g", "b")
    np.testing.assert_array_equal(np.asarray(converted.values),
                                  np.asarray(fitkit.read_samples(path, rgb=True).values))
    assert fitkit.read_samples(path, like=band_model).channels == ("450nm", "550nm", "650nm")
    assert fitkit.read_samples(path).channels == ("450nm", "550nm", "650nm")

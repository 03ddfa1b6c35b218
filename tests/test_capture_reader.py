"""The capture manifest reader (fitkit.io.read_capture): the layout, and every malformed variant refused in one
line naming the manifest and the field, before any pixel is read."""

import json
import os

import numpy as np
import pytest

import fitkit.io
from fitkit.export import write_exr_table
from fitkit.io import FormatError, read_capture

W, H = 5, 4


def _dir(theta, phi):
    t, p = np.radians(theta), np.radians(phi)
    return [float(np.sin(t) * np.cos(p)), float(np.sin(t) * np.sin(p)), float(np.cos(t))]


def make(folder, n=3, **changes):
    """A small valid capture in ``folder``; ``changes`` replace manifest fields (None removes one)."""
    folder.mkdir(exist_ok=True)
    images = []
    for k in range(n):
        value = np.full((H, W), 0.1 * (k + 1))
        write_exr_table(folder / f"img_{k}.exr", {"R": value, "G": value, "B": value})
        images.append({"file": f"img_{k}.exr", "wi": _dir(20 + 10 * k, 0), "wo": _dir(30, 180), "scale": 2.0})
    doc = {"format": "fitkit-capture", "version": 1, "width": W, "height": H, "channels": ["R", "G", "B"],
           "values": "radiance", "images": images}
    for key, value in changes.items():
        if value is None:
            doc.pop(key, None)
        else:
            doc[key] = value
    path = folder / "capture.json"
    path.write_text(json.dumps(doc))
    return path


def test_reads_the_layout(tmp_path):
    path = make(tmp_path)
    c = read_capture(tmp_path)  # the folder stands for its capture.json
    assert c.path == path and (c.width, c.height, c.channels) == (W, H, ("R", "G", "B"))
    assert c.n_configs == 3 and c.distant and c.values == "radiance" and c.mask is None
    np.testing.assert_allclose(c.images[1].wi, _dir(30, 0))
    assert c.images[0].scale == 2.0
    img = c.image(2)
    assert img.shape == (H, W, 3) and img.dtype == np.float32
    np.testing.assert_allclose(img, 0.3, rtol=1e-6)
    assert c.mask_map().all()


def test_mask_normals_and_direction_maps(tmp_path):
    make(tmp_path)
    mask = np.ones((H, W))
    mask[0, 0] = 0
    write_exr_table(tmp_path / "mask.exr", {"Y": mask})
    n = np.zeros((H, W, 3))
    n[..., 2] = 1
    write_exr_table(tmp_path / "normals.exr", {"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]})
    d = {name: np.full((H, W), v) for name, v in zip(("wi.X", "wi.Y", "wi.Z", "wo.X", "wo.Y", "wo.Z"),
                                                      [0.0, 0.0, 1.0, 0.6, 0.0, 0.8])}
    write_exr_table(tmp_path / "dirs.exr", d)
    doc = json.loads((tmp_path / "capture.json").read_text())
    doc.update(mask="mask.exr", normals="normals.exr")
    doc["images"][1] = {"file": "img_1.exr", "directions": "dirs.exr"}
    (tmp_path / "capture.json").write_text(json.dumps(doc))
    c = read_capture(tmp_path / "capture.json")
    assert not c.distant
    assert c.mask_map().sum() == H * W - 1 and not c.mask_map()[0, 0]
    wi, wo = c.directions(1)
    assert wi.shape == (H, W, 3)
    np.testing.assert_allclose(wo[2, 3], [0.6, 0.0, 0.8], rtol=1e-6)
    np.testing.assert_allclose(c.normal_map()[..., 2], 1.0)


@pytest.mark.parametrize("changes, field", [
    ({"format": "something"}, "'format'"),
    ({"version": 2}, "'version'"),
    ({"width": 0}, "'width'"),
    ({"width": 1 << 20}, "'width'"),
    ({"width": 16384, "height": 16384}, "'width'"),  # past MAX_TEXELS, refused before any image is opened
    ({"height": 2.5}, "'height'"),
    ({"channels": []}, "'channels'"),
    ({"channels": ["R", "R"]}, "'channels'"),
    ({"values": "irradiance"}, "'values'"),
    ({"saturation": -1}, "'saturation'"),
    ({"images": []}, "'images'"),
    ({"images": "img_0.exr"}, "'images'"),
    ({"colour": "red"}, "'colour'"),
    ({"mask": "/etc/passwd"}, "'mask'"),
    ({"mask": "../outside.exr"}, "'mask'"),
    ({"mask": "absent.exr"}, "'mask'"),
])
def test_malformed_manifests_name_the_field(tmp_path, changes, field):
    path = make(tmp_path, **changes)
    with pytest.raises(FormatError) as err:
        read_capture(path)
    message = str(err.value)
    assert str(path) in message and field in message and "\n" not in message


def _edit_image(tmp_path, k, **entry):
    path = make(tmp_path)
    doc = json.loads(path.read_text())
    doc["images"][k].update(entry)
    for key in [key for key, v in entry.items() if v is None]:
        del doc["images"][k][key]
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("entry, field", [
    ({"wi": [0, 0, 2]}, "images[1].wi"),  # not a unit vector
    ({"wi": [0.6, 0, -0.8]}, "images[1].wi"),  # below the surface
    ({"wo": [0, 1]}, "images[1].wo"),
    ({"wo": None}, "images[1].wo"),
    ({"wi": [0, 0, float("nan")]}, "images[1].wi"),
    ({"scale": 0}, "images[1].scale"),
    ({"file": "img_9.exr"}, "images[1].file"),
    ({"exposure": 2}, "images[1].exposure"),
    ({"directions": "img_0.exr"}, "images[1]"),  # both wi/wo and a direction map
])
def test_malformed_image_entries_name_the_image(tmp_path, entry, field):
    path = _edit_image(tmp_path, 1, **entry)
    with pytest.raises(FormatError) as err:
        read_capture(path)
    assert f"'{field}" in str(err.value) and str(path) in str(err.value)


def test_images_of_another_size_or_without_the_channels(tmp_path):
    path = make(tmp_path)
    write_exr_table(tmp_path / "img_1.exr", {"R": np.zeros((H, W + 1)), "G": np.zeros((H, W + 1)),
                                             "B": np.zeros((H, W + 1))})
    with pytest.raises(FormatError, match=r"images\[1\].file.*6×4"):
        read_capture(path)
    write_exr_table(tmp_path / "img_1.exr", {"Y": np.zeros((H, W))})
    with pytest.raises(FormatError, match=r"images\[1\].file.*channels \['R', 'G', 'B'\]"):
        read_capture(path)


def test_damaged_and_foreign_image_files(tmp_path):
    path = make(tmp_path)
    data = (tmp_path / "img_2.exr").read_bytes()
    (tmp_path / "img_2.exr").write_bytes(b"P6\n" + data[3:])
    with pytest.raises(FormatError, match=r"images\[2\].file.*not an OpenEXR file"):
        read_capture(path)
    (tmp_path / "img_2.exr").write_bytes(data[:40])  # truncated inside the header
    with pytest.raises(FormatError, match=r"images\[2\].file"):
        read_capture(path)


def test_not_json_and_too_large(tmp_path):
    path = tmp_path / "capture.json"
    path.write_text("{not json")
    with pytest.raises(FormatError, match="not JSON"):
        read_capture(path)
    path.write_text("[1, 2]")
    with pytest.raises(FormatError, match="a JSON object"):
        read_capture(path)
    with open(path, "wb") as fh:
        fh.truncate(fitkit.io._capture.MAX_MANIFEST_BYTES + 1)
    with pytest.raises(FormatError, match="file size"):
        read_capture(path)
    with pytest.raises(FileNotFoundError):
        read_capture(tmp_path / "absent.json")


def test_a_link_out_of_the_folder_is_refused(tmp_path):
    outside = tmp_path / "outside"
    make(outside)
    inner = tmp_path / "capture"
    path = make(inner)
    os.symlink(outside / "img_0.exr", inner / "link.exr")
    doc = json.loads(path.read_text())
    doc["images"][0]["file"] = "link.exr"
    path.write_text(json.dumps(doc))
    with pytest.raises(FormatError, match="link leading out"):
        read_capture(path)


def test_bad_normals_are_found_when_read(tmp_path):
    path = make(tmp_path, normals="normals.exr")
    n = np.zeros((H, W, 3))
    n[..., 2] = 1
    n[3, 2] = [1.0, 0.0, 0.0]  # in the surface's plane
    write_exr_table(tmp_path / "normals.exr", {"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]})
    c = read_capture(path)
    with pytest.raises(FormatError, match=r"normals, texel \(x=2, y=3\)"):
        c.normal_map()

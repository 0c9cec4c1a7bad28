import json

import numpy as np
import pytest

from magcal import __version__
from magcal.calibration import calibrate
from magcal.errors import InputError
from magcal.profile import build_profile, load_calibration, read_profile, write_profile


@pytest.fixture(scope="module")
def profile_doc(paper_sim):
    recording, _, _ = paper_sim
    cal = calibrate(recording, "2")
    return cal, build_profile(cal, sensor={"unit_id": "U1", "model": "sim", "mag_unit": "counts"},
                              subject={"athlete_id": "A-17", "segment": "left forearm"})


def test_write_read_apply_round_trip(tmp_path, profile_doc, paper_sim):
    cal, doc = profile_doc
    path = write_profile(doc, tmp_path / "p.json")
    loaded = load_calibration(path)
    raw = paper_sim[0].mag[:100]
    np.testing.assert_allclose(loaded.apply(raw), cal.apply(raw), rtol=1e-12)
    stored = json.loads(path.read_text())
    assert stored["format"] == "magcal-profile" and stored["format_version"] == 1
    assert stored["software"] == f"magcal {__version__}" and stored["method"] == "kondo-2"
    assert stored["subject"] == {"athlete_id": "A-17", "segment": "left forearm"}
    assert len(stored["calibration"]["alignment_zyz_deg"]) == 3
    assert set(stored["uncertainty"]) >= {"sensitivity", "offset", "alignment_zyz_deg"}
    assert stored["quality"]["samples"] == 6000


def corrupt(doc, path, value):
    doc = json.loads(json.dumps(doc))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@pytest.mark.parametrize("path, value, message", [
    (("calibration", "offset"), KeyError, "'offset' is a required property"),
    (("calibration", "soft_iron"), [[1, 0], [0, 1]], "calibration/soft_iron"),
    (("calibration", "soft_iron"), [[1, 0, 0], [0, 1, 0], [0, 0, 0]], "singular"),
    (("calibration", "alignment"), [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "not a rotation"),
    (("calibration", "alignment"), [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "not a rotation"),
    (("format_version",), 2, "format_version 2"),
    (("format",), "other", "not a valid magcal profile"),
])
def test_invalid_profiles_are_refused(tmp_path, profile_doc, path, value, message):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(corrupt(profile_doc[1], path, value)))
    with pytest.raises(InputError, match=message):
        read_profile(bad)


def test_non_finite_and_broken_json(tmp_path, profile_doc):
    text = json.dumps(profile_doc[1]).replace('"offset": [', '"offset": [NaN, ', 1)
    text = text.replace('NaN, ', 'NaN, 0, 0], "x": [', 1)
    bad = tmp_path / "nan.json"
    bad.write_text(text)
    with pytest.raises(InputError, match="non-finite"):
        read_profile(bad)
    (tmp_path / "trunc.json").write_text(json.dumps(profile_doc[1])[:200])
    with pytest.raises(InputError, match="not valid JSON"):
        read_profile(tmp_path / "trunc.json")
    with pytest.raises(InputError, match="does not exist"):
        read_profile(tmp_path / "missing.json")

"""OpenSim itself reads ``posture --format opensense`` output: its IMU placer and IMU inverse
kinematics put the model's IMU frame where the ``.sto`` says, so that the frame convention of
magcal's OpenSense files (CONTRACTS 6: ENU z-up, ``sensor_to_opensim_rotations = -pi/2 0 0``)
is checked by OpenSim, not by our reading of its sources. Runs where ``opensim`` is installed
(the test extra installs it on Linux, Python 3.11)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.cli import main
from magcal.formats.opensense import read_sto
from magcal.geometry import rotation_from_wxyz, wxyz
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import error_angles, heading_offset, remove_heading_offset

osim = pytest.importorskip("opensim")

SENSOR_TO_OPENSIM = (-math.pi / 2, 0.0, 0.0)


def _pelvis_model(path) -> None:
    """The smallest model OpenSense can place an IMU on: a pelvis on a free joint."""
    model = osim.Model()
    model.setName("pelvis_only")
    pelvis = osim.Body("pelvis", 10.0, osim.Vec3(0), osim.Inertia(1, 1, 1))
    model.addBody(pelvis)
    model.addJoint(osim.FreeJoint("ground_pelvis", model.getGround(), pelvis))
    model.finalizeConnections()
    model.printToXML(str(path))


def _imu_frame_in_ground(model_path, motion_path) -> tuple[np.ndarray, Rotation]:
    """Times and the placed IMU frame's orientation in OpenSim's ground along the IK motion."""
    model = osim.Model(str(model_path))
    state = model.initSystem()
    table = osim.TimeSeriesTable(str(motion_path))
    labels = list(table.getColumnLabels())
    in_degrees = table.getTableMetaDataAsString("inDegrees") == "yes"
    coordinates = model.getCoordinateSet()
    frame = osim.Frame.safeDownCast(model.getComponent("/bodyset/pelvis/pelvis_imu"))
    matrices = []
    for i in range(table.getNumRows()):
        row = table.getRowAtIndex(i)
        for j, name in enumerate(labels):
            coordinate = coordinates.get(name)
            rotational = coordinate.getMotionType() == 1
            value = math.radians(row[j]) if rotational and in_degrees else row[j]
            coordinate.setValue(state, value, False)
        model.realizePosition(state)
        m = frame.getTransformInGround(state).R().asMat33()
        matrices.append([[m.get(a, b) for b in range(3)] for a in range(3)])
    return np.array(table.getIndependentColumn()), Rotation.from_matrix(np.array(matrices))


@pytest.mark.slow
def test_opensense_places_and_tracks_our_sto(tmp_path):
    osim.Logger.setLevelString("error")
    calibration, _ = simulate(SimulationConfig(duration_s=40.0, rate_hz=50.0), seed=3)
    recording, _ = simulate(SimulationConfig(duration_s=8.0, rate_hz=50.0,
                                             motion="validation"), seed=3)  # the same unit
    calibration.meta.update(unit_id="U1", segment="pelvis")
    recording.meta.update(unit_id="U1", segment="pelvis")
    cal_path, rec_path = tmp_path / "cal.csv", tmp_path / "U1.csv"
    profile, sto = tmp_path / "p.json", tmp_path / "walk.sto"
    calibration.save(cal_path)
    recording.save(rec_path)
    assert main(["calibrate", str(cal_path), "--method", "2", "-o", str(profile)]) == 0
    assert main(["posture", str(rec_path), "--profile", str(profile), "--format", "opensense",
                 "-o", str(sto)]) == 0

    model = tmp_path / "pelvis.osim"
    _pelvis_model(model)
    rotations = osim.Vec3(*SENSOR_TO_OPENSIM)
    placer = osim.IMUPlacer()
    placer.set_model_file(str(model))
    placer.set_orientation_file_for_calibration(str(sto))
    placer.set_sensor_to_opensim_rotations(rotations)
    placer.set_base_imu_label("pelvis_imu")
    placer.set_base_heading_axis("z")
    placer.run(False)
    placed = tmp_path / "placed.osim"
    placer.getCalibratedModel().printToXML(str(placed))

    _, time_s, columns = read_sto(sto)
    ik = osim.IMUInverseKinematicsTool()
    ik.set_model_file(str(placed))
    ik.set_orientations_file(str(sto))
    ik.set_sensor_to_opensim_rotations(rotations)
    ik.set_results_directory(str(tmp_path))
    ik.set_time_range(0, float(time_s[0]))
    ik.set_time_range(1, float(time_s[-1]))  # the tool stops at 2 s unless told
    ik.run(False)
    times, frame = _imu_frame_in_ground(placed, tmp_path / "ik_walk.mot")
    assert len(times) == len(time_s)

    # OpenSim's ground is y up: back to magcal's ENU z-up world
    q_opensim = wxyz(Rotation.from_rotvec(SENSOR_TO_OPENSIM).inv() * frame)
    q_file = columns["pelvis_imu"]
    heading, inclination = error_angles(remove_heading_offset(
        q_opensim, heading_offset(q_opensim, q_file)), q_file)
    # OpenSim follows the file up to the placer's heading turn: measured 0.02 / 0.11 deg RMS
    # (heading / inclination), 0.9 deg at most; a wrong frame convention is tens of degrees off
    for error in (heading, inclination):
        assert np.degrees(np.sqrt(np.mean(error ** 2))) < 0.25
        assert np.degrees(np.abs(error)).max() < 2.0

    q_true = recording.ref_quat[np.searchsorted(recording.time, times - 1e-9)]
    heading, _ = error_angles(remove_heading_offset(q_opensim, heading_offset(q_opensim, q_true)),
                              q_true)
    assert np.degrees(np.sqrt(np.mean(heading ** 2))) < 1.0  # and the truth, as VQF does
    assert rotation_from_wxyz(q_true).magnitude().max() > 0.3  # the trial really moves

"""common/recording/versions.py: the library versions a run notes, and what a divergence says of them."""

from zenav.common.recording.versions import LIBRARIES, library_versions, version_drift


def test_library_versions_names_every_library_that_shapes_the_numbers():
    v = library_versions()
    assert list(v) == list(LIBRARIES)
    assert v["mujoco"] and v["numpy"]  # installed: the sim and every figure need them


def test_drift_names_each_library_that_moved_with_both_versions():
    running = {"mujoco": "4.1.0", "numpy": "2.4.6", "scipy": "1.18.0"}
    recorded = {"mujoco": "4.0.1", "numpy": "2.4.6", "scipy": "1.17.1"}
    assert version_drift(recorded, running) == "recorded with mujoco 4.0.1, running 4.1.0; scipy 1.17.1, running 1.18.0"
    assert version_drift(running, running) == ""


def test_drift_of_a_recording_without_versions_says_so():
    assert "records no versions" in version_drift(None, {"mujoco": "4.0.1"})
    assert "records no versions" in version_drift({}, {"mujoco": "4.0.1"})

"""The mirrored-view fix started without history at a moment where most views are mirrored."""

from __future__ import annotations

import numpy as np
import pytest
import skelfuse as sf
from skelfuse.net.sources import SimScene


def fused_errors(scene: SimScene, person: int, n0: int, frames: int = 50) -> np.ndarray:
    """Mean joint error (mm) per frame of ``person`` fused from frame ``n0`` on with a fresh fuser."""
    fuser, j, errors = sf.Fuser(scene.rig, "robust"), scene.sessions[0].positions.shape[2], []
    for n in range(n0, n0 + frames):
        positions = np.zeros((scene.rig.num_cameras, j, 3), np.float32)
        confidence = np.zeros((scene.rig.num_cameras, j), np.uint8)
        for k in range(scene.rig.num_cameras):
            _, ids, p, c = scene.camera_frame(k, n)
            b = ids.tolist().index(person + 1)
            positions[k], confidence[k] = p[b], c[b]
        fused = fuser.fuse(positions, confidence).positions
        errors.append(np.nanmean(np.linalg.norm(fused - scene.truth_in_world(n)[person], axis=-1)))
    return np.array(errors)


@pytest.mark.parametrize("n0", [112, 126])
def test_a_start_with_two_of_three_views_mirrored_does_not_lock_mirrored(n0):
    # Frame 112 of this scene (forward and backward through the ping-pong cycle): camera 0 and 1
    # mirrored, camera 2 right; soon after, camera 0 sees the back straight on and labels it right.
    # Fusion started here used to keep person 1 mirrored for good (~300 mm; CI failed on it).
    scene = SimScene("paper3", people=2, seconds=4)
    errors = fused_errors(scene, 0, n0)
    assert np.median(errors) < 40, np.median(errors)

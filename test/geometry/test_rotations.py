"""The nearest rotation to a matrix, as SIF-Net's rotation pooling projects its means."""
from __future__ import annotations

import numpy as np
import roma
import torch

from vistracker_ros.geometry.rotations import nearest_rotation


def test_the_nearest_rotation_is_roma_special_procrustes_also_for_a_reflection():
    rng = np.random.default_rng(0)
    m = torch.from_numpy(rng.normal(size=(200, 3, 3)).astype(np.float32))
    assert (torch.det(m) < 0).sum() > 50          # reflections among them: the sign flip is exercised
    got = torch.stack([nearest_rotation(x) for x in m])
    assert got.dtype == torch.float32
    torch.testing.assert_close(got, roma.special_procrustes(m), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.det(got), torch.ones(200), atol=1e-5, rtol=0)

import numpy as np
import torch

from vistracker_ros.geometry.nearest import nearest_distance, nearest_index


def _brute(a, b, valid, la, lb):
    d = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1)
    d[~np.broadcast_to(valid[:, None], d.shape)] = np.inf
    d[la[:, :, None] != lb[:, None]] = np.inf
    return d.argmin(2), d.min(2)


def test_nearest_matches_brute_force_with_validity_and_labels():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 640, (3, 50, 2)).astype(np.float32)   # pixels: large coordinates
    b = rng.uniform(0, 640, (3, 200, 2)).astype(np.float32)
    valid = rng.random((3, 200)) > 0.3
    la, lb = rng.integers(0, 3, (3, 50)), rng.integers(0, 3, (3, 200))
    idx_ref, dist_ref = _brute(a, b, valid, la, lb)
    ta, tb = torch.from_numpy(a), torch.from_numpy(b)
    labels = (torch.from_numpy(la), torch.from_numpy(lb))
    idx = nearest_index(ta, tb, torch.from_numpy(valid), labels).numpy()
    dist = nearest_distance(ta, tb, torch.from_numpy(valid), labels).numpy()
    assert idx.shape == (3, 50)
    assert (idx == idx_ref).mean() > 0.99   # float32 against float64: near-equal partners may swap
    np.testing.assert_allclose(dist, dist_ref, atol=1e-2)


def test_nearest_distance_gradient_is_the_minimum_s():
    a = torch.tensor([[[0.0, 0.0, 0.0]]], requires_grad=True)
    b = torch.tensor([[[3.0, 4.0, 0.0], [0.0, 0.0, 2.0], [5.0, 5.0, 5.0]]], requires_grad=True)
    d = nearest_distance(a, b)
    d.sum().backward()
    assert abs(d.item() - 2.0) < 1e-6
    np.testing.assert_allclose(a.grad[0, 0].numpy(), [0, 0, -1], atol=1e-6)
    np.testing.assert_allclose(b.grad[0].numpy(), [[0, 0, 0], [0, 0, 1], [0, 0, 0]], atol=1e-6)

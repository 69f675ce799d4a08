"""The task on torch tensors (app/arrays.py): the same code as on numpy arrays gives the same
observation, reward terms and terminations, on a joined path of dense and 0.1 m-spaced paths,
through resets of some worlds, for both rewards."""

import math

import numpy as np
import pytest
import torch

from app import paths as P
from app.arrays import namespace
from app.geometry import relative, wrap_angle
from app.task import PathTask, TaskConfig

FIELDS = ("obs", "extra", "reward", "paper_cte", "paper_he", "geo_cte", "geo_he", "nearest",
          "progress", "done", "success", "dropped", "off_path", "bad_distance", "timeout")


def _same(a, b, what: str) -> None:
    assert isinstance(b, torch.Tensor), what
    b = b.numpy()
    if a.dtype == bool or a.dtype.kind == "i":
        np.testing.assert_array_equal(a, b, err_msg=what)
    else:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=what)


@pytest.mark.parametrize("reward", ["paper", "precise"])
def test_path_task_on_torch_tensors_matches_numpy(reward):
    paths = [P.TrackedPath(P.gradual_sine()), P.TrackedPath(P.arc(0.8, math.pi, 0.1)),
             P.TrackedPath(P.figure_eight(1.5)), P.TrackedPath(P.lane_change(spacing=0.1))]
    joined = P.TrackedPath.joined(paths)
    rng = np.random.default_rng(7)
    n = 24
    part = rng.integers(0, len(paths), n)
    weights = ({"distance_weight": 0.25, "balance_weight": 0.25, "heading_weight": 0.5}
               if reward == "precise" else {})
    cfg = TaskConfig(reward=reward, time_limit=20.0, **weights)
    on_np = PathTask(joined, n, cfg, part=part)
    on_torch = PathTask(joined.to_torch(), n, cfg, part=torch.from_numpy(part))
    s = np.zeros(n)

    def poses_at(s):
        out = []
        for k, si in zip(part, s, strict=True):
            x, y, yaw = paths[k].pose_at(si)
            pay = (x + rng.normal(0, 0.05), y + rng.normal(0, 0.05), yaw + rng.normal(0, 0.1))
            spread = 0.275 + rng.normal(0, 0.03, 2)
            c, sn = math.cos(pay[2]), math.sin(pay[2])
            out.append([(pay[0] + spread[0] * c, pay[1] + spread[0] * sn, pay[2] + 0.1),
                        (pay[0] - spread[1] * c, pay[1] - spread[1] * sn, pay[2] - 0.2), pay])
        return np.array(out)

    z = np.full(n, 0.55)
    poses = poses_at(s)
    results = [(on_np.reset(poses, z), on_torch.reset(torch.from_numpy(poses),
                                                      torch.from_numpy(z)))]
    for step in range(1, 60):
        s = np.minimum(s + 0.1 * rng.uniform(0.5, 1.5, n), [paths[k].length for k in part])
        poses, act = poses_at(s), rng.uniform(-0.6, 0.6, (n, 5))
        z = np.where(rng.random(n) < 0.05, 0.1, 0.55)  # some drops
        time = np.full(n, 0.5 * step)  # and time-outs
        results.append((on_np.evaluate(poses, z, time, act),
                        on_torch.evaluate(*map(torch.from_numpy, (poses, z, time, act)))))
        if step % 20 == 0:  # some worlds start again
            ids = np.flatnonzero(rng.random(n) < 0.5)
            s[ids] = 0.0
            poses = poses_at(s)
            results.append((on_np.reset(poses, z, ids),
                            on_torch.reset(torch.from_numpy(poses), torch.from_numpy(z),
                                           torch.from_numpy(ids))))
    flags = np.array([[getattr(a, f).any() for f in ("success", "dropped", "timeout")]
                      for a, _ in results])
    assert flags.any(axis=0).all()  # every kind of ending was exercised
    for a, b in results:
        for name in FIELDS:
            _same(getattr(a, name), getattr(b, name), name)
        assert a.reward_terms.keys() == b.reward_terms.keys()
        for name, value in a.reward_terms.items():
            _same(np.broadcast_to(value, b.reward_terms[name].shape), b.reward_terms[name],
                  name)


def test_geometry_and_the_namespace_keep_numpy_as_numpy():
    a = np.array([[0.0, 0.0, 3.0], [1.0, 2.0, -3.0]])
    b = np.array([[1.0, 0.0, -3.0], [0.0, 0.0, 3.1]])
    assert namespace(a) is np and namespace(1.0) is np
    assert isinstance(wrap_angle(4.0), np.ndarray | float)
    got = relative(torch.from_numpy(a), torch.from_numpy(b))
    assert isinstance(got, torch.Tensor)
    np.testing.assert_allclose(got.numpy(), relative(a, b), rtol=0, atol=1e-15)
    angles = np.array([-math.pi - 1e-12, -math.pi, 0.0, math.pi, 7.0, -7.0])
    np.testing.assert_array_equal(wrap_angle(torch.from_numpy(angles)).numpy(),
                                  wrap_angle(angles))

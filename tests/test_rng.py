"""Per-scene generators (lrvq.rng): a scene's draws do not depend on the scenes around it."""

import torch

from lrvq.rng import SceneRNG, scene_seed, uniform


def test_scene_seed_is_stable_and_distinct():
    assert scene_seed(0, 5) == scene_seed(0, 5)
    assert len({scene_seed(0, k) for k in range(100)} | {scene_seed(1, 0)}) == 101
    assert 0 <= scene_seed(2**40, "s|10") < 2**63


def test_rows_draw_the_same_numbers_for_a_scene_whatever_its_neighbours():
    alone = SceneRNG.from_keys(7, ["b"]).rows([3]).rand((3, 4))
    mixed = SceneRNG.from_keys(7, ["a", "b", "c"]).rows([2, 3, 1]).rand((6, 4))
    assert torch.equal(mixed[2:5], alone)


def test_rows_of_a_padded_grid_skip_padding():
    mask = torch.tensor([[True, False, False], [True, True, False]])
    u = SceneRNG.from_keys(1, ["x", "y"]).rows_of(mask).rand((6, 2))
    assert torch.equal(u[[1, 2, 5]], torch.zeros(3, 2))
    narrow = SceneRNG.from_keys(1, ["y"]).rows_of(torch.tensor([[True, True]])).rand((2, 2))
    assert torch.equal(u[3:5], narrow)  # padding width does not shift a scene's draws


def test_streams_continue_and_plain_generators_still_work():
    rng = SceneRNG.from_keys(0, [0]).rows([2])
    assert not torch.equal(rng.rand((2, 3)), rng.rand((2, 3)))
    g = torch.Generator().manual_seed(3)
    assert uniform((4,), g).shape == (4,)

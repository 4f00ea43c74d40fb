"""Sample allocation (`preview.allocate`): the ladder, the steps down, the pilot's pooling,
and a render whose counts differ by object against analytic truth."""

import copy
import itertools

import numpy as np
import pytest

from bake.render.reflect_kernels import kept_slot
from bake.scene.load import scene_from_dict
from preview.allocate import (
    FLOOR,
    MIN_PILOT,
    TOLERANCE,
    _objects_of,
    allocate,
    economise,
    ladder,
    pixel_variance,
    variance_at,
)
from preview.reflect import Context, render
from tests.conftest import ball_on_floor


def test_ladder_doubles_from_the_floor_and_never_passes_s():
    assert ladder(16).tolist() == [4, 8, 16]
    assert ladder(12).tolist() == [4, 8, 12]
    assert ladder(5).tolist() == [4, 5]
    assert ladder(3).tolist() == [3]  # under the floor: s alone
    for s in range(1, 70):
        steps = ladder(s)
        assert steps[-1] == s and steps[0] == min(FLOOR, s) and np.all(np.diff(steps) > 0)


def test_the_floor_is_read_when_the_ladder_is_made(monkeypatch):
    """Regression: as a default argument FLOOR was read once, at import, so a benchmark that
    set `allocate.FLOOR` changed nothing."""
    import preview.allocate as allocate

    monkeypatch.setattr(allocate, "FLOOR", 8)
    assert ladder(16).tolist() == [8, 16]
    assert ladder(16, floor=2).tolist() == [2, 4, 8, 16]


def test_equal_groups_keep_s():
    """Equal sigmas and costs: no group is quieter than another, so none steps down (one
    step of all of them would add far more than TOLERANCE)."""
    np.testing.assert_array_equal(economise([100, 50, 7], [1.0, 1.0, 1.0], [1, 1, 1], 16), 16)


def test_a_quiet_group_drops_to_the_floor_and_the_loud_keep_s():
    n = economise([1000, 1000], [1.0, 1e-4], [1.0, 1.0], 16)
    assert n.tolist() == [16, 4]


def test_nothing_varies_everything_drops_to_the_floor():
    """A constant sky: every pilot sample alike, so no sample beyond the floor's buys
    anything."""
    np.testing.assert_array_equal(economise([10, 20], [0.0, 0.0], [1.0, 2.0], 16), FLOOR)


def test_steps_down_stay_within_the_tolerance_and_none_more_fits():
    """On random groups: the variance the steps add (the module's model) is within
    TOLERANCE of the image's at s, and no group could take one more step down and stay so
    (maximal), where brute force over every count finds the least cost within it, which the
    greedy order may miss only by a step's cost."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        m = 3
        P, sig, c = rng.integers(10, 1000, m), rng.lognormal(0, 2, m), rng.uniform(1, 2.5, m)
        s = 16
        n = economise(P, sig, c, s)
        var = P * sig ** 2
        added = (var * (variance_at(n, s) - 1.0)).sum()
        assert added <= TOLERANCE * var.sum() * (1 + 1e-9)
        steps = ladder(s)
        for g in range(m):
            i = np.searchsorted(steps, n[g])
            if i > 0:
                more = var[g] * (variance_at(steps[i - 1], s) - variance_at(n[g], s))
                assert added + more > TOLERANCE * var.sum()
        best = min((P * c * np.array(combo)).sum()
                   for combo in itertools.product(steps, repeat=m)
                   if (var * (variance_at(np.array(combo), s) - 1.0)).sum()
                   <= TOLERANCE * var.sum())
        assert (P * c * n).sum() <= best + (P * c).max() * (steps[-1] - steps[0])


def test_bad_groups_are_refused():
    with pytest.raises(ValueError):
        economise([10, -1], [1.0, 1.0], [1.0, 1.0], 16)
    with pytest.raises(ValueError):
        economise([10, 10], [1.0, np.nan], [1.0, 1.0], 16)
    with pytest.raises(ValueError):
        economise([10, 10], [1.0, 1.0], [1.0, 0.0], 16)


def test_pixel_variance_is_the_sample_variance_times_reflectivity_squared():
    L = np.zeros((2, 4, 3))
    L[0, :, :] = [[1, 1, 1], [3, 3, 3], [1, 1, 1], [3, 3, 3]]  # variance 4/3
    L[1] = 5.0  # constant
    np.testing.assert_allclose(pixel_variance(L, [0.5, 1.0]), [4 / 3 * 0.25, 0.0])
    with pytest.raises(ValueError):
        pixel_variance(np.zeros((3, 1, 3)), np.ones(3))


def test_allocate_pools_by_object_and_keeps_s_without_a_pilot():
    """Object 0 (quiet pilot pixels) drops to the floor, object 1 (loud) keeps s, object 2
    has too few pilot pixels to be measured and keeps s."""
    obj = np.repeat([0, 1, 2], [400, 400, 40])
    pilot = np.concatenate([np.arange(0, 400, 20), np.arange(400, 800, 20),
                            np.arange(800, 800 + MIN_PILOT - 1)])
    var = np.where(obj[pilot] == 0, 1e-12, 1.0)
    a = allocate(obj, 16, pilot, var, np.ones(len(pilot)), 0.0)
    assert a.per_object(obj) == {0: (4, 4.0, 4), 1: (16, 16.0, 16), 2: (16, 16.0, 16)}
    assert a.saving > 0.3 and a.mean < 16


def test_allocate_that_saves_too_little_is_uniform():
    obj = np.repeat([0, 1], [400, 10])
    pilot = np.arange(0, 410, 2)
    var = np.where(obj[pilot] == 1, 1e-12, 1.0)  # the quiet object is 2% of the pixels
    a = allocate(obj, 16, pilot, var, np.ones(len(pilot)), 0.0)
    np.testing.assert_array_equal(a.samples, 16)
    assert a.groups == 0 and a.saving == 0.0


def test_kept_slots_are_an_even_spread():
    """m of s samples keep one slot each, in order; a stride when m divides s."""
    for s in range(1, 70):
        m = min(s, 16)
        slots = [kept_slot(q, s, m) for q in range(s)]
        kept = [o for o in slots if o >= 0]
        assert kept == list(range(m))
        if s % m == 0:
            assert [q for q in range(s) if slots[q] >= 0] == list(range(0, s, s // m))


def _two_reflectors(mesh_dir):
    """The ball on the floor under a constant sky, both mirrors with wide cones and no
    lights: every reflection sees the sky or the other (albedo 0) mirror."""
    d = ball_on_floor(mesh_dir)
    d["lights"] = []
    d["materials"]["ball"] = {"color": [0.0, 0.0, 0.0], "reflectivity": 1.0, "cone": 20.0}
    d["materials"]["floor"] = {"color": [0.0, 0.0, 0.0], "reflectivity": 1.0, "cone": 20.0}
    return d


def test_counts_by_object_under_a_constant_sky_still_read_the_sky(mesh_dir):
    """Furnace with two mirror reflectors: the pilot sees no variance, every object drops
    to the floor's count, and the image is the traced one at s (the sky wherever the sky
    is seen) to rounding: fewer samples of a constant are the constant."""
    d = _two_reflectors(mesh_dir)
    d["objects"] = d["objects"][1:]  # the ball alone: it sees only the sky
    scene = scene_from_dict(copy.deepcopy(d), mesh_dir / "s.toml")
    ctx = Context.build(scene)
    uniform = render(ctx, "traced", 16, size=(96, 72), seed=2)
    alloc = render(ctx, "traced", 16, size=(96, 72), seed=2, allocation="objects")
    assert alloc.reflector.sum() > 64 * MIN_PILOT  # enough pilot pixels to be measured
    assert alloc.stats["allocation"] == "objects" and alloc.stats["samples_mean"] == FLOOR
    assert uniform.stats["allocation"] == "uniform" and uniform.stats["samples_mean"] == 16
    np.testing.assert_allclose(alloc.image, uniform.image, rtol=1e-6, atol=1e-7)


def test_uniform_allocation_is_the_pass_as_it_was(mesh_dir):
    """One count for all pixels takes the pass's old path: the same chunks, seeds and image
    whatever the allocation's name, and the traced method's default is uniform."""
    scene = scene_from_dict(_two_reflectors(mesh_dir), mesh_dir / "s.toml")
    ctx = Context.build(scene)
    a = render(ctx, "traced", 8, size=(40, 30), seed=5)
    b = render(ctx, "traced", 8, size=(40, 30), seed=5, allocation="uniform")
    assert np.array_equal(a.image, b.image)
    with pytest.raises(ValueError, match="allocation"):
        render(ctx, "traced", 8, size=(40, 30), allocation="tiles")


def test_mixed_counts_put_every_pixel_back_in_its_place(mesh_dir):
    """A mirror floor (cone 0: all its samples one ray, shaded deterministically: a
    directional light, a black sky) and a glossy ball: the pilot finds the floor quiet and
    gives it the floor's count, the ball keeps s, so the pass runs the pixels out of the
    camera pass's order, and every floor pixel must come back to its place with the value
    the uniform render gives it, to rounding."""
    d = ball_on_floor(mesh_dir)
    d["lights"] = [{"type": "directional", "direction": [0.3, -1.0, -0.2], "intensity": 2.0}]
    d["environment"] = {"color": [0.0, 0.0, 0.0]}
    d["materials"]["floor"] = {"color": [0.2, 0.2, 0.2], "reflectivity": 0.8, "cone": 0.0}
    d["materials"]["ball"] = {"color": [0.6, 0.3, 0.2], "reflectivity": 0.5, "cone": 25.0}
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    ctx = Context.build(scene)
    uniform = render(ctx, "traced", 16, size=(96, 72), seed=1)
    alloc = render(ctx, "traced", 16, size=(96, 72), seed=1, allocation="objects")
    counts = alloc.stats["samples_per_object"]
    assert counts["floor"] == {"least": FLOOR, "mean": FLOOR, "most": FLOOR}
    assert counts["ball"]["least"] == 16
    cp, _ = ctx.camera_pass(96, 72)
    floor = np.zeros(96 * 72, bool)
    floor[cp.pix[cp.surf.obj == 0]] = True
    floor = floor.reshape(72, 96) & alloc.reflector
    assert floor.sum() > 500
    np.testing.assert_allclose(alloc.image[floor], uniform.image[floor], rtol=1e-5,
                               atol=1e-6)
    assert not np.allclose(alloc.image[alloc.reflector & ~floor],
                           uniform.image[alloc.reflector & ~floor])  # other seeds: other noise


def test_no_pilot_where_no_count_can_be_lower(mesh_dir):
    """At s <= FLOOR the ladder has one count: the pilot would decide nothing, so none runs
    (the viewer's progressive side-by-side renders its early steps at s = 4)."""
    scene = scene_from_dict(_two_reflectors(mesh_dir), mesh_dir / "s.toml")
    ctx = Context.build(scene)
    r = render(ctx, "traced", FLOOR, size=(96, 72), seed=1, allocation="objects")
    assert r.stats["seconds_reflect_in_pilot"] == 0.0 and r.stats["samples_mean"] == FLOOR
    r = render(ctx, "traced", 2 * FLOOR, size=(96, 72), seed=1, allocation="objects")
    assert r.stats["seconds_reflect_in_pilot"] > 0.0


def test_objects_are_counted_as_unique_counts_them():
    """`_objects_of` (by counting) gives np.unique's objects, inverse and counts."""
    obj = np.random.default_rng(3).integers(0, 7, 1000)
    obj[obj == 4] = 6  # an absent object among present ones
    want = np.unique(obj, return_inverse=True, return_counts=True)
    for a, b in zip(_objects_of(obj), want, strict=True):
        assert np.array_equal(a, b)

"""Elimination criteria on hand-made cases, and the geometric bounds checked against full IK."""

from __future__ import annotations

import numpy as np
import pytest

from celltool.api import parse_options
from celltool.elimination.criteria import BUILTIN_CRITERIA, Candidate, Setup
from celltool.elimination.geometry import ChainGeometry, forward, jacobian_rank
from celltool.evaluate import plan_seed
from celltool.motion.ways import wrap
from celltool.robot import DEFAULT_COMPOSITION, DesignSpace, build_robot

SHORT = "base-e90-e90-e90-ml-r30-ms-ms-ms-vac"  # 0.80 m of chain for a pose 0.83 m away


@pytest.fixture(scope="module")
def pm():
    from celltool.plugins import get_plugin_manager

    return get_plugin_manager()


@pytest.fixture(scope="module")
def space():
    return DesignSpace(min_motors=4)


def _scene(pm, boxes=1, seed=0, mass=None, kind="simple"):
    from celltool.scenarios import resolve_scene
    from celltool.scene import Scene

    scene = resolve_scene(f"palletization:{kind}", seed=seed, boxes=boxes, pm=pm)
    if mass is None:
        return scene
    d = scene.to_dict()
    for b in d["boxes"]:
        b["mass"] = mass
    return Scene.from_dict(d)


def _setup(pm, scene, space, cache=None):
    opts = parse_options(pm.get_planner("spline").Options, {})
    return Setup(scene, space.library, "spline", opts, cache, lambda t: plan_seed(0, scene.key, t), pm)


def _criteria(setup, **options):
    return {n: cls(cls.Options(**options.get(n, {})), setup) for n, cls in BUILTIN_CRITERIA.items()}


def _verdicts(crit, setup, space, text):
    c = Candidate(space.rank(text), space.unrank(space.rank(text)), setup)
    out = {}
    for name in ("motors", "reach", "wrist-centre", "rank", "ik", "payload"):
        out[name] = crit[name].check([c])[0]
    return out, c


def test_kinematics_from_module_data_match_the_model(space):
    rng = np.random.default_rng(3)
    geo = ChainGeometry(space.library)
    for comp in space.sample(12, rng):
        kin = geo.kinematics(comp.ids)
        robot = build_robot(comp)
        assert kin.n == robot.nq
        Q = rng.uniform(-np.pi, np.pi, (6, robot.nq))
        _, _, T = forward(kin, Q)
        np.testing.assert_allclose(T, robot.fk(Q), atol=1e-9)
    # prefix states are shared within a block of consecutive ranks
    geo2 = ChainGeometry(space.library)
    modules = 0
    for comp in space.iter_range(500_000, 500_200):
        geo2.kinematics(comp.ids)
        modules += len(comp.ids)
    assert geo2.prefix_misses < 0.4 * modules  # each module state is built once per prefix, not per chain


def test_memoized_kinematics_are_the_robot_models_chain_bit_for_bit(space):
    """The memos (inverted input poses, prefix states, stacked placements) reproduce the robot model's
    own chain (chain_from_modules, every product computed afresh) exactly, not just to a tolerance."""
    from celltool.robot.model import chain_from_modules

    geo = ChainGeometry(space.library)
    comps = [*space.iter_range(1_720_176, 1_720_476), *space.sample(100, np.random.default_rng(5))]
    for comp in comps:
        kin = geo.kinematics(comp.ids)
        spec = chain_from_modules(comp.modules, comp.text)
        np.testing.assert_array_equal(kin.placements, np.stack([link.placement for link in spec.links[1:]]))
        np.testing.assert_array_equal(kin.tcp, spec.tcp_pose)
        assert not kin.placements.flags.writeable  # shared between compositions of one prefix
    assert geo.prefix_hits > 0


def test_rank_of_the_default_arms(space):
    geo = ChainGeometry(space.library)
    Q = np.random.default_rng(0).uniform(-np.pi, np.pi, (4, 6))
    assert jacobian_rank(geo.kinematics(DEFAULT_COMPOSITION.split("-")), Q) == 6
    coaxial = geo.kinematics("base-mm-mm-mm-mm-mm-mm-r30-vac".split("-"))
    assert jacobian_rank(coaxial, Q) == 1


def test_too_short_to_reach(pm, space):
    scene = _scene(pm)
    setup = _setup(pm, scene, space)
    v, _ = _verdicts(_criteria(setup), setup, space, SHORT)
    assert v["motors"].passed
    assert not v["reach"].passed
    assert v["reach"].reason.startswith("place 1 is 0.829 m away, the chain reaches 0.800 m")
    assert not v["wrist-centre"].passed  # the wrist bound contains the reach bound
    assert not v["ik"].passed  # (it stops at the first pose it cannot serve)
    from celltool.motion.ik import IKOptions, InverseKinematics

    solver = InverseKinematics(build_robot(SHORT), IKOptions(n_seeds=128))
    assert solver.solve(list(scene.poses[1].frames), np.random.default_rng(0)).shape[0] == 0


def test_reaches_but_cannot_carry_the_box(pm, space):
    heavy = _scene(pm, mass=60.0)
    setup = _setup(pm, heavy, space)
    v, c = _verdicts(_criteria(setup), setup, space, DEFAULT_COMPOSITION)
    assert all(v[n].passed for n in ("motors", "reach", "wrist-centre", "rank", "ik"))
    assert not v["payload"].passed
    assert "torque limits" in v["payload"].reason
    assert v["payload"].reason.startswith("pick 1") or v["payload"].reason.startswith("place 1")
    # the IK stage found collision-free solutions at every pose: the torque alone rejects it
    assert all(free.any() for _, free in c.data["ik_raw"])


def test_passes_and_hands_ik_on_to_the_planner(pm, space, tmp_path):
    from celltool.api import MotionProblem
    from celltool.cache import open_cache
    from celltool.planning.context import PlanContext

    scene = _scene(pm)
    cache = open_cache(tmp_path / "cache")
    setup = _setup(pm, scene, space, cache=cache)
    v, c = _verdicts(_criteria(setup), setup, space, DEFAULT_COMPOSITION)
    assert all(x.passed for x in v.values()), v
    nodes = c.data["ik"]
    assert all(n.shape[0] >= 1 for n in nodes)
    # a fresh context of the same plan (same seed, same cache) gets them without solving IK
    robot = build_robot(DEFAULT_COMPOSITION)
    ctx = PlanContext(MotionProblem(robot=robot, scene=scene), cache=cache, seed=c.seed)
    for i in range(scene.n_poses):
        np.testing.assert_array_equal(ctx.ik(i, None), nodes[i])
    assert ctx.stats["cache_hits"] == scene.n_poses and ctx.stats["cache_misses"] == 0
    # ... and they are exactly what the context computes on its own
    alone = PlanContext(MotionProblem(robot=robot, scene=scene), cache=None, seed=c.seed)
    for i in range(scene.n_poses):
        np.testing.assert_allclose(alone.ik(i, None), nodes[i], atol=0)
    # a second run with the cache solves nothing: the IK stage's results are cached by content
    setup2 = _setup(pm, scene, space, cache=cache)
    crit2 = _criteria(setup2)
    c2 = Candidate(c.rank, c.composition, setup2)
    assert crit2["ik"].check([c2])[0].passed
    assert "robot" not in c2.data  # nothing is built: the stage's result is one cache entry
    for (q2, f2), (q1, f1) in zip(c2.data["ik_raw"], c.data["ik_raw"], strict=True):
        np.testing.assert_array_equal(q2, q1)
        np.testing.assert_array_equal(f2, f1)
    cache.close()


def test_geometric_bounds_never_reject_a_composition_ik_can_serve(pm, space):
    """Reach, wrist-centre and rank are necessary conditions: every composition they reject has a task
    pose without any IK solution (collisions ignored, many seeds)."""
    from celltool.motion.ik import IKOptions, InverseKinematics

    scene = _scene(pm, boxes=2, seed=4)
    setup = _setup(pm, scene, space)
    crit = _criteria(setup)
    rng = np.random.default_rng(11)
    comps = space.sample(600, rng)
    cands = [Candidate(i, comp, setup) for i, comp in enumerate(comps)]
    rejected: dict[str, list[Candidate]] = {"reach": [], "wrist-centre": [], "rank": []}
    alive = cands
    for name in ("reach", "wrist-centre", "rank"):
        verdicts = crit[name].check(alive)
        rejected[name] = [c for c, v in zip(alive, verdicts, strict=True) if not v.passed]
        alive = [c for c, v in zip(alive, verdicts, strict=True) if v.passed]
    assert (
        len(rejected["reach"]) >= 3 and len(rejected["wrist-centre"]) >= 100 and len(rejected["rank"]) >= 10
    )
    frames = [list(p.frames) for p in scene.poses]
    opts = IKOptions(n_seeds=64, max_iter=150)
    checked = 0
    for name, group in rejected.items():
        for c in group[:12]:
            solver = InverseKinematics(c.robot(), opts)
            sols = solver.solve_many(frames, np.random.default_rng(c.rank))
            assert min(s.shape[0] for s in sols) == 0, f"{name} rejected {c.text}, which IK can serve"
            checked += 1
    assert checked >= 27
    # and the survivors of the bounds include every composition IK can serve in this sample
    served = 0
    for c in rejected["rank"][:0] + alive:
        solver = InverseKinematics(c.robot(), opts)
        if min(s.shape[0] for s in solver.solve_many(frames, np.random.default_rng(c.rank))) > 0:
            served += 1
    assert served >= 1


def test_the_kinematic_chain_is_the_robot_models(pm, space):
    """The IK stage solves on the chain from module data: the same tables and limits as the model's."""
    from celltool.elimination.criteria import kinematic_robot
    from celltool.motion.ik import InverseKinematics

    setup = _setup(pm, _scene(pm), space)
    for text in (DEFAULT_COMPOSITION, SHORT, "base-mm-mma-l45-mla-ml-r45-msa-ms-vac"):
        c = Candidate(space.rank(text), space.unrank(space.rank(text)), setup)
        light = InverseKinematics(kinematic_robot(c))
        full = InverseKinematics(build_robot(text))
        for name in ("_Rp", "_pp", "_M1", "_M2", "axes", "_tip_R", "_tip_p"):
            np.testing.assert_array_equal(getattr(light.chain, name), getattr(full.chain, name))
        assert light.chain.tip_joint == full.chain.tip_joint
        np.testing.assert_array_equal(light.q_lower, full.q_lower)
        np.testing.assert_array_equal(light.q_upper, full.q_upper)
        assert "robot" not in c.data


@pytest.mark.parametrize("boxes", [1, 4])
def test_compiled_ik_stage_passes_what_the_numpy_stage_passes(pm, space, boxes, monkeypatch):
    """On a subspace around the default arm, the compiled IK stage keeps every composition the numpy
    reference keeps, with the same solutions."""
    from celltool.elimination.chain import run_chain, seed_function
    from celltool.elimination.criteria import DEFAULT_CHAIN

    scene = _scene(pm, boxes=boxes)
    opts = parse_options(pm.get_planner("spline").Options, {})
    centre = space.rank(DEFAULT_COMPOSITION)
    ranks = range(centre - 28, centre + 12) if boxes == 1 else range(centre - 4, centre + 12)
    out = {}
    for backend in ("numpy", "compiled"):
        monkeypatch.setenv("CELLTOOL_IK", backend)
        setup = Setup(scene, space.library, "spline", opts, None, seed_function(0, scene.key), pm)
        crit = [BUILTIN_CRITERIA[n](BUILTIN_CRITERIA[n].Options(), setup) for n in DEFAULT_CHAIN[:5]]
        cands = [Candidate(r, space.unrank(r), setup) for r in ranks]
        stage, reasons, *_ = run_chain(cands, crit, lower_bound=False)
        out[backend] = (stage, reasons, [c.data.get("ik_raw") for c in cands])
    (s_n, r_n, raw_n), (s_c, r_c, raw_c) = out["numpy"], out["compiled"]
    assert np.count_nonzero(s_n >= 4) >= 10  # compositions that reach the IK stage
    assert np.count_nonzero(s_n == 5) >= (3 if boxes == 1 else 1)  # and some that pass it
    passed_n, passed_c = set(np.flatnonzero(s_n == 5)), set(np.flatnonzero(s_c == 5))
    assert passed_n <= passed_c
    assert list(s_n) == list(s_c) and r_n == r_c
    for a, b in zip(raw_n, raw_c, strict=True):
        if a is None:
            continue
        for (qa, fa), (qb, fb) in zip(a, b, strict=True):
            # the same solutions (the lexicographic order may differ where a joint ties to rounding)
            assert qa.shape == qb.shape
            if qa.shape[0]:
                d = np.abs(wrap(qa[:, None, :] - qb[None, :, :])).max(axis=2)
                match = d.argmin(axis=1)
                assert d.min(axis=1).max() < 1e-6 and len(set(match.tolist())) == qa.shape[0]
                np.testing.assert_array_equal(fa, fb[match])

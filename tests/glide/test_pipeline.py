"""End to end on the synthetic demonstrator: planner, segmentation, localisation, instances."""

import jax
import numpy as np
import pytest

from jaxabs import glide


@pytest.fixture(scope="module")
def demo():
    return glide.simulate(jax.random.key(3))


@pytest.fixture(scope="module")
def fixations(demo):
    tag_map = dict(demo.tags)
    cal = glide.calibrate_from_tags(demo.calib_images, demo.intrinsics, tag_map,
                                    demo.calib_slam_poses)
    poses = glide.apply_similarity(cal, demo.slam_poses)
    f, kept = glide.fixations_from_gaze(demo.gaze_px, demo.intrinsics, poses,
                                        plane_height=demo.scene.cube_size / 2,
                                        table_radius=demo.scene.table_radius)
    return f, demo.labels[kept], cal


@pytest.fixture(scope="module")
def segmentation(demo, fixations):
    f, _, _ = fixations
    return glide.infer_segments(f, demo.plans, key=jax.random.key(0), lambda_m=90.0,
                                lambda_s=0.9, d_max=1.2, method="mixture")


def test_planner():
    plans = glide.enumerate_plans(glide.TowerTask(order=("blue", "red", "green")))
    assert plans == [(("pick", "blue", "blue-location"), ("place", "blue", "building-area"),
                      ("pick", "red", "red-location"), ("place", "red", "atop-blue"),
                      ("pick", "green", "green-location"), ("place", "green", "atop-red"))]
    all_plans = glide.enumerate_plans(glide.TowerTask(cubes=("a", "b", "c", "d")))
    assert len(all_plans) == 24 and len(set(all_plans)) == 24
    assert all(len(p) == 8 for p in all_plans)
    det = glide.enumerate_plans(glide.TowerTask(cubes=("a", "b", "c"), order=("a", "b", "c"),
                                                max_detours=1))
    assert sorted(len(p) for p in det) == [6, 8, 8]
    lp = glide.plan_log_prior(det, length_bias=1.0)
    np.testing.assert_allclose(np.exp(lp).sum(), 1.0)
    assert lp[0] > lp[1]  # shorter plans are more likely
    with pytest.raises(ValueError, match="order"):
        glide.TowerTask(cubes=("a",), order=("b",))
    with pytest.raises(TypeError, match="task"):
        glide.enumerate_plans("tower")


def test_simulate_statistics_and_determinism(demo, fixations):
    again = glide.simulate(jax.random.key(3), render=False)
    np.testing.assert_array_equal(again.gaze_px, demo.gaze_px)
    f, labels, cal = fixations
    # Each action's dwell lasts dwell_s = (0.8, 1.4) s at 60 Hz: 48 to 84 gaze samples.
    per_segment = np.bincount(demo.labels)
    assert np.all((per_segment[::2] >= 48) & (per_segment[::2] <= 84)), per_segment[::2]
    assert len(per_segment) == 2 * len(demo.plan) - 1
    assert np.all(np.diff(labels) >= 0) and labels.max() == 2 * len(demo.plan) - 2
    # Only gaze rays missing the table plane are dropped (seed 3: 7 of 710).
    assert len(labels) == len(f) and len(demo.gaze_px) - 10 <= len(f) < len(demo.gaze_px)
    rates = glide.fit_rates(f, labels, d_max=1.2)
    # eq. 14-15 by hand: consecutive steps inside one segment, even = action, odd = transition.
    d = np.linalg.norm(np.diff(f, axis=0), axis=1)
    same = labels[1:] == labels[:-1]
    d_act, d_tr = d[same & (labels[1:] % 2 == 0)], d[same & (labels[1:] % 2 == 1)]
    np.testing.assert_allclose(rates["mean_step_action"], d_act.mean(), rtol=1e-12)  # float64
    np.testing.assert_allclose(rates["mean_step_transition"], d_tr.mean(), rtol=1e-12)
    np.testing.assert_allclose(rates["lambda_m"], 1 / d_act.mean(), rtol=1e-12)
    np.testing.assert_allclose(rates["lambda_s"], 1 / (1.2 - d_tr).mean(), rtol=1e-12)
    # thesis 3.5.1: 0.81 cm within actions, 6.29 cm in transitions; the simulator's
    # cluster_step and transition step set ours (1.4 cm and 6.0 cm on this seed).
    assert d_act.mean() < 0.25 * d_tr.mean()
    assert cal.residual < 0.01


def test_fit_rates_recovers_exponential_rates():
    rng = np.random.default_rng(0)
    # a 1D walk along x: steps ~ Exp(rate 50) inside actions, D_max - step ~ Exp(rate 5)
    steps_a = rng.exponential(1 / 50, 4000)
    steps_t = 1.0 - rng.exponential(1 / 5, 4000)
    steps = np.concatenate([steps_a, steps_t])
    x = np.concatenate([[0.0], np.cumsum(steps)])
    f = np.stack([x, np.zeros_like(x)], 1)
    labels = np.concatenate([np.zeros(4001, int), np.ones(4000, int)])
    r = glide.fit_rates(f, labels, d_max=1.0)
    np.testing.assert_allclose(r["lambda_m"], 50, rtol=0.05)
    np.testing.assert_allclose(r["lambda_s"], 5, rtol=0.05)


def test_segmentation_and_localisation_on_clean_demo(demo, fixations, segmentation):
    f, labels, _ = fixations
    seg = segmentation
    true_cuts = np.append(np.searchsorted(labels, np.arange(2 * len(demo.plan) - 1)), len(f))
    assert seg.plan == demo.plan
    assert np.mean(np.abs(np.asarray(seg.cuts) - true_cuts)) < 3.0
    loc = glide.localise(f, seg)
    for cube, pos in demo.cube_positions.items():
        mean, cov = loc[glide.cube_location(cube)]
        assert np.linalg.norm(mean - pos) < 0.1, cube
        assert cov.shape == (2, 2) and cov[0, 1] == 0 and np.all(np.diag(cov) > 0)
    assert np.linalg.norm(loc[glide.BUILDING_AREA][0] - demo.item_positions["building-area"]) < .15
    # the building area combines the 5 place segments: larger spread than any cube
    assert np.trace(loc[glide.BUILDING_AREA][1]) > max(
        np.trace(loc[glide.cube_location(c)][1]) for c in demo.cube_positions)


def test_methods_share_result_type(demo, fixations):
    f, labels, _ = fixations
    kw = dict(lambda_m=90.0, lambda_s=0.9, d_max=1.2)
    s_is = glide.infer_segments(f, demo.plans, key=jax.random.key(1), num_samples=2000,
                                method="is", **kw)
    s_dp = glide.infer_segments(f, demo.plans, key=jax.random.key(1), method="dp", **kw)
    for s in (s_is, s_dp):
        c = np.asarray(s.cuts)
        assert c.shape == (2 * len(demo.plan),) and c[0] == 0 and c[-1] == len(f)
        assert np.all(np.diff(c) >= 0)
    w = np.exp(np.asarray(s_is.extras.log_weights, np.float64))
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-4)  # float32 log-weights, 2000 terms
    np.testing.assert_allclose(float(s_is.ess), 1.0 / np.sum(w**2), rtol=1e-3)  # Kish's ESS
    marg = np.exp(np.asarray(s_dp.extras.log_marginals))
    np.testing.assert_allclose(marg.sum(1), 1.0, rtol=1e-3)
    with pytest.raises(ValueError, match="method"):
        glide.infer_segments(f, demo.plans, key=jax.random.key(1), method="mcmc", **kw)
    with pytest.raises(ValueError, match="fixations"):
        glide.infer_segments(f[:, :1], demo.plans, key=jax.random.key(1), **kw)


def test_instance_learning_finds_colours(demo, fixations, segmentation):
    f, _, _ = fixations
    f3 = np.concatenate([f, np.full((len(f), 1), demo.scene.cube_size / 2)], 1)
    fpx = np.asarray(glide.project_points(f3, demo.ceiling_intrinsics, demo.ceiling_pose))
    inst = glide.learn_instances(demo.ceiling_image, fpx, segmentation)
    import cv2
    colours = dict(demo.scene.colours)
    lab_ref = {c: cv2.cvtColor(np.uint8([[colours[c]]]), cv2.COLOR_BGR2LAB)[0, 0].astype(float)
               for c in colours}
    for cube, model in inst.models.items():
        nearest = min(lab_ref, key=lambda c: np.linalg.norm(lab_ref[c] - model.colour_mean))
        assert nearest == cube
    assert set(inst.models) == set(demo.cube_positions)
    found = inst.detect(demo.new_image)
    from jaxabs.glide._render import project_np
    hits = 0
    for cube, (px, _) in found.items():
        true = project_np(np.array([[*demo.new_positions[cube], demo.scene.cube_size / 2]]),
                          demo.ceiling_intrinsics, demo.ceiling_pose)[0]
        hits += np.linalg.norm(px - true) < 25
    assert hits >= 4


def test_parallax_correction_puts_noise_free_fixations_on_the_cubes():
    """Noise-free dwells on the cubes' top faces, ray-cast back, land on the cubes within 1 cm
    once each action's rays are cast onto its item's surface; the single mid-cube plane puts
    them ~4 cm beyond the cubes, away from the person (the bias seen in Fig. 18)."""
    cfg = glide.DemoConfig(noise_px=0.0, outlier_rate=0.0, offtable_rate=0.0, anchor_offset=0.0)
    demo = glide.simulate(jax.random.key(11), config=cfg, render=False)
    h0 = demo.scene.cube_size / 2
    f, kept = glide.fixations_from_gaze(demo.gaze_px, demo.intrinsics, demo.camera_to_world,
                                        plane_height=h0, table_radius=demo.scene.table_radius)
    labels = demo.labels[kept]
    cuts = np.append(np.searchsorted(labels, np.arange(2 * len(demo.plan) - 1)), len(f))
    seg = glide.Segmentation.from_cuts([demo.plan], cuts)
    fc, heights = glide.correct_parallax(demo.gaze_px[kept], demo.intrinsics,
                                         demo.camera_to_world[kept], seg,
                                         cube_size=demo.scene.cube_size, base_height=h0)
    np.testing.assert_allclose(glide.surface_heights(demo.plan, 0.065)[:4], [0.065, 0, 0.065,
                                                                             0.065])
    assert set(np.unique(heights)) <= {h0, *glide.surface_heights(demo.plan, 0.065)}
    person = demo.camera_to_world[:, :2, 3].mean(0)
    loc, loc_mid = glide.localise(fc, seg), glide.localise(f, seg)
    outward = []
    for cube, pos in demo.cube_positions.items():
        sym = glide.cube_location(cube)
        assert np.linalg.norm(loc[sym][0] - pos) < 0.01, cube
        assert np.linalg.norm(loc_mid[sym][0] - pos) > 0.01, cube
        outward.append((loc_mid[sym][0] - pos) @ (pos - person) / np.linalg.norm(pos - person))
    assert min(outward) > 0.01 and np.mean(outward) > 0.025, outward
    # the tower levels line up again on the building area
    ba = demo.item_positions[glide.BUILDING_AREA]
    assert np.linalg.norm(loc[glide.BUILDING_AREA][0] - ba) < 0.02
    assert np.linalg.norm(loc_mid[glide.BUILDING_AREA][0] - ba) > 0.05
    with pytest.raises(ValueError, match="gaze_px"):
        glide.correct_parallax(demo.gaze_px, demo.intrinsics, demo.camera_to_world[:3], seg,
                               cube_size=0.065)

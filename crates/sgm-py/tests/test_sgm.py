"""The Python package against the Rust code under it: the same forecasts, the same scores,
inputs of every dtype, every error a Python exception, two predictors in two threads."""

import json
import os
import re
import threading
from pathlib import Path

import numpy as np
import pytest

import sgm
from sgm import _sgm

ROOT = Path(__file__).resolve().parents[3]
STREAM = ROOT / "examples" / "streaming" / "zara1_tracks.csv"


def frames():
    """The sample stream's frames: (time, ids int64 [N], xy float64 [N, 2])."""
    rows = np.loadtxt(STREAM, delimiter=",", skiprows=1)
    out = []
    for t in np.unique(rows[:, 0]):
        sel = rows[rows[:, 0] == t]
        out.append((float(t), sel[:, 1].astype(np.int64), sel[:, 2:4].copy()))
    return out


def run(predictor, stream, ids=lambda ids: ids):
    """Feeds every frame and returns each frame's forecast."""
    got = []
    for t, i, xy in stream:
        predictor.update(t, ids(i), xy)
        got.append(predictor.forecast())
    return got


def collide(a, b):
    """TrajNet++'s collision test, written again in numpy from its definition: a_i and b_j
    collide when, at the two ends or the middle of some step, they are within 0.2 m.
    a [W, N, T, 2], b [W, N, T, 2] -> [W, N, N]."""
    f32 = np.float32
    gap = a[:, :, None] - b[:, None, :]  # [W, N, N, T, 2]
    start, end = gap[..., :-1, :], gap[..., 1:, :]
    near = np.zeros(gap.shape[:3], dtype=bool)
    for part in (f32(0.0), f32(0.5), f32(1.0)):
        p = start + part * (end - start)
        d2 = p[..., 0] * p[..., 0] + p[..., 1] * p[..., 1]
        near |= (d2 <= f32(0.2) * f32(0.2)).any(axis=-1)
    return near


def first_mode_collisions(forecast):
    """Pairs of people whose first modes collide (:func:`collide`) in one frame's forecast."""
    first = forecast.paths[None, :, 0].astype(np.float32)  # [1, M, T', 2]
    return int(np.triu(collide(first, first)[0], k=1).sum())


def assert_reordered(plain, ruled):
    """Each person's K paths in ``ruled`` are ``plain``'s, reordered, with the probabilities in place."""
    for a, b in zip(plain, ruled):
        assert np.array_equal(a.ids, b.ids)
        assert np.array_equal(a.probs, b.probs), "the probabilities stay in place"
        for pa, pb in zip(a.paths, b.paths):
            order = lambda paths: sorted(map(bytes, paths))
            assert order(pa) == order(pb)


def test_scene_modes_reorder_each_persons_paths_so_the_first_modes_do_not_collide():
    stream = frames()
    plain = run(sgm.Predictor("zara1"), stream)
    scene = run(sgm.Predictor("zara1", scene_modes=True), stream)
    assert_reordered(plain, scene)
    before = sum(first_mode_collisions(f) for f in plain)
    after = sum(first_mode_collisions(f) for f in scene)
    assert before > 0 and after == 0, (before, after)


def test_min_risk_puts_each_persons_medoid_first():
    stream = frames()
    plain = run(sgm.Predictor("zara1"), stream)
    risk = run(sgm.Predictor("zara1", min_risk=True), stream)
    assert_reordered(plain, risk)
    moved = 0
    for a, b in zip(plain, risk):
        for paths, probs, ruled in zip(a.paths, a.probs, b.paths):
            # risk_k = sum_j p_j ADE(k, j), in numpy; its argmin is the first path.
            ade = np.linalg.norm(paths[:, None] - paths[None, :], axis=-1).mean(-1)
            medoid = int(np.argmin(ade @ probs))
            assert np.array_equal(ruled[0], paths[medoid])
            moved += medoid != 0
    assert moved > 0


def data_dir():
    for d in [os.environ.get("SGM_DATA_DIR"), ROOT.parent / "shared" / "datasets", ROOT / "datasets"]:
        if d and (Path(d) / "eth_ucy" / "hotel").is_dir():
            return str(d)
    return None


def assert_matches_reference(got, model, device="cpu", robot=None):
    """``got`` (a forecast per frame of the sample stream) is what the Rust predictor gives the
    same stream on ``device`` with ``robot``, to 1e-6; returns the people compared."""
    text = _sgm.reference_stream(model, str(STREAM), device, robot)
    reference = [json.loads(l) for l in text.splitlines()]
    assert len(got) == len(reference) == len(frames()) > 30
    compared = 0
    for f, r in zip(got, reference):
        assert f.ids.tolist() == [p["id"] for p in r["people"]]
        for m, person in enumerate(r["people"]):
            paths = np.array([mode["path"] for mode in person["modes"]])
            probs = np.array([mode["probability"] for mode in person["modes"]])
            np.testing.assert_allclose(f.paths[m], paths, rtol=0, atol=1e-6)
            np.testing.assert_allclose(f.probs[m], probs, rtol=0, atol=1e-6)
            np.testing.assert_allclose(f.times, person["times"], rtol=0, atol=1e-9)
            compared += 1
    return compared


def test_the_stream_matches_the_rust_predictor():
    got = run(sgm.Predictor("zara1"), frames())
    assert assert_matches_reference(got, "zara1") > 100
    last = got[-1]
    dt, t_obs, t_pred, k = sgm.Predictor("zara1").grid
    assert last.paths.shape == (len(last.ids), k, t_pred, 2)
    assert last.probs.dtype == np.float32 and last.paths.dtype == np.float64
    np.testing.assert_allclose(last.probs.sum(axis=1), 1.0, atol=1e-5)


def most_seen_id():
    ids, counts = np.unique(np.concatenate([i for _, i, _ in frames()]), return_counts=True)
    return int(ids[counts.argmax()])


def test_a_robot_is_the_ego_as_in_rust_and_a_string_robot_id_is_the_same():
    robot = most_seen_id()
    got = run(sgm.Predictor("zara1", robot=robot), frames())
    assert assert_matches_reference(got, "zara1", robot=robot) > 100
    # The ego changes the model's frame, so the forecasts are not robot=None's.
    plain = run(sgm.Predictor("zara1"), frames())
    assert any(
        len(g.ids) > 0 and g.ids.tolist() == p.ids.tolist() and np.abs(g.paths - p.paths).max() > 1e-3
        for g, p in zip(got, plain)
    )
    named = run(
        sgm.Predictor("zara1", robot=f"person-{robot}"),
        frames(),
        ids=lambda i: [f"person-{v}" for v in i.tolist()],
    )
    # Interned in another order (the robot's name first), so compared id by id; reordering
    # the agents moves the forecasts by float rounding at most.
    for g, n in zip(got, named):
        assert sorted(n.ids) == sorted(f"person-{v}" for v in g.ids.tolist())
        by_name = dict(zip(n.ids, n.paths))
        for v, paths in zip(g.ids.tolist(), g.paths):
            np.testing.assert_allclose(by_name[f"person-{v}"], paths, rtol=0, atol=1e-4)


def test_an_id_unseen_longer_than_max_unseen_is_dropped_and_not_before():
    # Two walkers 0.4 s apart; id 2 is last seen at t = 2.0.
    def walk(p, until):
        for k in range(int(round(until / 0.4)) + 1):
            t = 0.4 * k
            ids = [1, 2] if t <= 2.0 + 1e-9 else [1]
            xy = [[0.5 * k, 0.0], [0.5 * k, 2.0]][: len(ids)]
            p.update(t, np.array(ids), np.array(xy))
        return p.forecast().ids.tolist()

    assert walk(sgm.Predictor("zara1"), 2.8) == [1, 2], "0.8 s unseen: kept"
    assert walk(sgm.Predictor("zara1"), 3.2) == [1], "1.2 s unseen: dropped"
    assert walk(sgm.Predictor("zara1", max_unseen=2.0), 3.2) == [1, 2]
    assert walk(sgm.Predictor("zara1", max_unseen=2.0), 4.4) == [1]


def test_device_flex_runs_the_flex_backend_as_rust_does():
    got = run(sgm.Predictor("zara1", device="flex"), frames())
    assert assert_matches_reference(got, "zara1", device="flex") > 100
    with pytest.raises(ValueError, match="tpu"):
        sgm.Predictor("zara1", device="tpu")


def test_string_ids_and_every_dtype_give_the_same_forecast():
    stream = frames()
    base = run(sgm.Predictor("zara1"), stream)
    named = run(sgm.Predictor("zara1"), stream, ids=lambda i: [f"person-{v}" for v in i])
    assert named[-1].ids == [f"person-{v}" for v in base[-1].ids.tolist()]
    np.testing.assert_array_equal(named[-1].paths, base[-1].paths)
    uuids = run(sgm.Predictor("zara1"), stream, ids=lambda i: np.array([f"{v:08x}-uuid" for v in i]))
    np.testing.assert_array_equal(uuids[-1].paths, base[-1].paths)
    # Conversions that keep every value: the same forecast to the bit.
    for convert_ids, convert_xy in [
        (lambda i: i.astype(np.int32), lambda xy: xy.tolist()),
        (lambda i: i.astype(np.uint16), lambda xy: xy),
        (lambda i: i.tolist(), lambda xy: [tuple(r) for r in xy]),
    ]:
        p = sgm.Predictor("zara1")
        for t, i, xy in stream:
            p.update(t, convert_ids(i), convert_xy(xy))
        f = p.forecast()
        assert f.ids.dtype == np.int64
        assert f.ids.tolist() == base[-1].ids.tolist()
        np.testing.assert_array_equal(f.paths, base[-1].paths)
    # float32 positions (rounded to 1e-6 m here): the same forecast to the model's precision.
    p = sgm.Predictor("zara1")
    for t, i, xy in stream:
        p.update(np.float32(t), i, xy.astype(np.float32))
    f = p.forecast()
    np.testing.assert_allclose(f.probs, base[-1].probs, atol=1e-3)
    np.testing.assert_allclose(f.paths[:, 0], base[-1].paths[:, 0], atol=1e-3)


def test_a_refused_frame_raises_and_leaves_the_predictor_as_it_was():
    stream = frames()
    p = sgm.Predictor("zara1")
    for t, i, xy in stream[:10]:
        p.update(t, i, xy)
    before = p.forecast()
    t, i, xy = stream[10]
    bad = xy.copy()
    bad[0, 0] = np.nan
    cases = [
        (lambda: p.update(t, i, bad), "not finite"),
        (lambda: p.update(stream[0][0], i, xy), "not after the last frame"),
        (lambda: p.update(float("nan"), i, xy), "not a finite number"),
        (lambda: p.update(t, i, xy[:, :1]), "must have 2 dimensions|must be \\[N, 2\\]"),
        (lambda: p.update(t, i[:-1], xy), "must be \\[N, 2\\]"),
        (lambda: p.update(t, np.concatenate([i[:1], i[:1]]), xy[:2]), "more than once|duplicate|twice"),
        (lambda: p.update(t, i.astype(np.float64), xy), "integers or strings"),
        (lambda: p.update(t, [2**64] * len(i), xy), "does not fit in int64"),
        (lambda: p.update(t, [f"s{v}" for v in i], xy), "one predictor takes one kind"),
        (lambda: p.update(t, i, np.array([["a", "b"]] * len(i))), "must hold numbers"),
        (lambda: p.update(t, "abc", xy), "not one str"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()
        after = p.forecast()
        assert after.ids.tolist() == before.ids.tolist()
        np.testing.assert_array_equal(after.paths, before.paths)
    p.update(t, i, xy)  # the good frame is still taken
    named = sgm.Predictor("zara1")
    with pytest.raises(ValueError, match="id 'walker' appears more than once"):
        named.update(0.0, ["walker", "walker"], [[0.0, 0.0], [1.0, 1.0]])
    p.reset()
    assert p.forecast().ids.tolist() == []


def test_constructor_and_batch_errors():
    with pytest.raises(FileNotFoundError, match="neither a model directory nor a shipped model"):
        sgm.Predictor("no-such-model")
    with pytest.raises(FileNotFoundError, match="without model_config.json"):
        sgm.Predictor(str(ROOT / "configs"))
    with pytest.raises(ValueError, match="device"):
        sgm.Predictor("zara1", device="tpu")
    with pytest.raises(ValueError, match="max_speed"):
        sgm.Predictor("zara1", max_speed=-1.0)
    x = np.zeros((2, 3, 8, 2), dtype=np.float32)
    with pytest.raises(ValueError, match="4 dimensions"):
        sgm.predict("zara1", x[0])
    with pytest.raises(ValueError, match="mask"):
        sgm.predict("zara1", x, np.ones((2, 2), dtype=bool))
    with pytest.raises(ValueError, match="padded agents must come after"):
        sgm.predict("zara1", x, np.array([[True, False, True], [True, True, True]]))
    with pytest.raises(ValueError, match="T_obs"):
        sgm.predict("zara1", np.zeros((1, 3, 5, 2)))
    bad = x.copy()
    bad[1, 2, 3, 1] = np.inf
    with pytest.raises(ValueError, match=re.escape("positions[1, 2, 3, 1]")):
        sgm.predict("zara1", bad)
    with pytest.raises(ValueError, match="split"):
        sgm.evaluate("hotel", data_dir=str(ROOT), split="dev")
    with pytest.raises(FileNotFoundError):
        sgm.evaluate("hotel", data_dir=str(ROOT / "no-such-dir"))
    with pytest.raises(ValueError, match="scene"):
        sgm.windows("atlantis", data_dir=str(ROOT))


def test_batch_forecasts_are_finite_and_padding_is_zero():
    steps = np.arange(8)[None, :, None] * 0.4  # four walkers at 1.2 m/s, 8 steps of 0.4 s
    start = np.array([[0.0, 0.0], [2.0, 1.0], [5.0, -1.0], [1.0, 4.0]])[:, None]
    heading = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.6, -0.8]])[:, None]
    obs = (start + 1.2 * steps * heading)[None]  # [1, 4, 8, 2]
    x = np.concatenate([obs, np.zeros((1, 2, 8, 2))], axis=1)
    mask = np.array([[True] * obs.shape[1] + [False, False]])
    paths, probs = sgm.predict("zara1", x, mask)
    assert paths.shape[:3] == (1, obs.shape[1] + 2, probs.shape[2])
    assert np.isfinite(paths).all()
    assert np.abs(paths[0, -2:]).max() == 0
    alone, _ = sgm.predict("zara1", obs.astype(np.float64))
    np.testing.assert_allclose(alone[0], paths[0, : obs.shape[1]], atol=1e-5)


def test_two_predictors_in_two_threads_match_one_thread():
    stream = frames()
    serial = [run(sgm.Predictor(m), stream)[-1] for m in ("zara1", "univ")]
    results = {}

    def worker(m):
        results[m] = run(sgm.Predictor(m), stream)[-1]

    threads = [threading.Thread(target=worker, args=(m,)) for m in ("zara1", "univ")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for m, want in zip(("zara1", "univ"), serial):
        np.testing.assert_array_equal(results[m].paths, want.paths)
    shared = sgm.Predictor("zara1")
    errors = []

    def feed():
        try:
            for _ in range(20):
                shared.forecast()
        except Exception as e:  # pragma: no cover - the failure being tested for
            errors.append(e)

    for t, i, xy in stream[:8]:
        shared.update(t, i, xy)
    threads = [threading.Thread(target=feed) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_one_predictor_shared_by_a_feeding_thread_and_forecasting_threads():
    # Calls are serialised, so every forecast a reader sees is the forecast after some whole
    # number of frames: one of the single-threaded run's per-frame forecasts, or the empty one.
    stream = frames()[:16]
    serial = run(sgm.Predictor("zara1"), stream)
    shared = sgm.Predictor("zara1")
    seen, errors, done = [], [], threading.Event()

    def feeder():
        try:
            for t, i, xy in stream:
                shared.update(t, i, xy)
        except Exception as e:  # pragma: no cover - the failure being tested for
            errors.append(e)
        finally:
            done.set()

    def reader():
        try:
            while not done.is_set():
                seen.append(shared.forecast())
            seen.append(shared.forecast())
        except Exception as e:  # pragma: no cover
            errors.append(e)

    threads = [threading.Thread(target=feeder)] + [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(seen) >= 2
    for f in seen:
        if len(f.ids) == 0:
            continue
        same = [s for s in serial if s.ids.tolist() == f.ids.tolist() and np.array_equal(s.times, f.times)]
        assert same, f.times
        np.testing.assert_array_equal(f.paths, same[0].paths)
    # The last forecasts came after the last frame.
    np.testing.assert_array_equal(seen[-1].paths, serial[-1].paths)


def collision_rates(top, truth, mask):
    """TrajNet++'s Col-I, Col-II and the truth's own rate (:func:`collide`); each agent of a window
    with two or more agents counts once."""
    n = mask.shape[1]
    others = mask[:, :, None] & mask[:, None, :] & ~np.eye(n, dtype=bool)[None]
    counted = mask & (mask.sum(axis=1, keepdims=True) >= 2)
    rate = lambda a, b: (collide(a, b) & others).any(axis=2)[counted].mean()
    return rate(top, top), rate(top, truth), rate(truth, truth), int(counted.sum())


def test_batch_predict_scores_as_sgm_eval_on_hotel():
    data = data_dir()
    if data is None:
        assert not os.environ.get("SGM_REQUIRE_DATA"), "no ETH/UCY data, and SGM_REQUIRE_DATA is set"
        pytest.skip("SKIPPED: no ETH/UCY data (set SGM_DATA_DIR)")
    positions, mask, scale = sgm.windows("hotel", data_dir=data)
    assert (scale == 1.0).all()
    dt, t_obs, t_pred, k = sgm.Predictor("hotel").grid
    paths, probs = sgm.predict("hotel", positions[:, :, :t_obs], mask)
    truth = positions[:, :, t_obs:]
    ade = np.linalg.norm(paths - truth[:, :, None], axis=-1).mean(axis=-1)  # [W, N, K]
    min_ade = ade.min(axis=-1)[mask].mean()
    scores = sgm.evaluate("hotel", data_dir=data)
    want = scores["scenes"]["hotel"]["min_ade"]
    assert abs(min_ade - want) < 1e-6, (min_ade, want)
    assert scores["scenes"]["hotel"]["agents"] == int(mask.sum())
    assert [b["method"] for b in scores["baselines"]] == ["CVM", f"CVM-S (K={k})"]
    print(f"hotel test: batch predict minADE {min_ade:.9f}, sgm.evaluate {want:.9f}")
    # The collision rates, from the same forecasts' most probable modes.
    w, n = mask.shape
    top = paths[np.arange(w)[:, None], np.arange(n)[None], probs.argmax(axis=-1)]
    col_i, col_ii, col_truth, agents = collision_rates(top, truth.astype(np.float32), mask)
    got = scores["scenes"]["hotel"]["collisions"]
    assert got["agents"] == agents, (got, agents)
    for name, mine in [("col_i", col_i), ("col_ii", col_ii), ("truth", col_truth)]:
        # One agent of difference at most: a forecast within float rounding of 0.2 m.
        assert abs(got[name] - mine) <= 1.0 / agents, (name, got[name], mine)
    assert 0.0 < col_truth < col_ii, (col_truth, col_ii)
    print(f"hotel test collisions: numpy {col_i:.4f} {col_ii:.4f} {col_truth:.4f}, sgm {got}")


def test_the_readme_snippet_prints_the_last_frames_forecast(capsys):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("### From Python"):]
    snippet = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    cwd = os.getcwd()
    os.chdir(ROOT)
    namespace = {}
    try:
        exec(compile(snippet, "README.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    # What it forecasts is the last frame's forecast of the stream, fed frame by frame here,
    # and what it prints is read from that forecast.
    f, want = namespace["f"], run(sgm.Predictor("zara1"), frames())[-1]
    assert f.ids.tolist() == want.ids.tolist() and len(f.ids) > 0
    np.testing.assert_array_equal(f.paths, want.paths)
    np.testing.assert_array_equal(f.probs, want.probs)
    printed = capsys.readouterr().out.strip()
    assert printed == (
        f"{len(want.ids)} people, best mode of id {want.ids[0]}: p = {want.probs[0, 0]:.2f}, "
        f"ends at {want.paths[0, 0, -1]}"
    ), printed


def require_data():
    data = data_dir()
    if data is None:
        assert not os.environ.get("SGM_REQUIRE_DATA"), "no data, and SGM_REQUIRE_DATA is set"
        pytest.skip("SKIPPED: no shared datasets (set SGM_DATA_DIR)")
    return data


def test_evaluate_obeys_its_split_scene_and_compare_options():
    data = require_data()
    test = sgm.evaluate("hotel", data_dir=data, compare=False)
    assert test["baselines"] == [] and list(test["scenes"]) == ["hotel"]
    val = sgm.evaluate("hotel", data_dir=data, split="val", compare=False)
    positions, mask, _ = sgm.windows("hotel", "val", data_dir=data)
    assert val["scenes"]["hotel"]["windows"] == len(mask) != test["scenes"]["hotel"]["windows"]
    assert val["scenes"]["hotel"]["agents"] == int(mask.sum())
    # Another scene's test split, scored with hotel's model.
    other = sgm.evaluate("hotel", data_dir=data, scene="zara1", compare=False)
    _, zmask, _ = sgm.windows("zara1", data_dir=data)
    assert list(other["scenes"]) == ["zara1"]
    assert other["scenes"]["zara1"]["agents"] == int(zmask.sum())
    with pytest.raises(ValueError, match="split"):
        sgm.evaluate("hotel", data_dir=data, split="dev")
    # Scene-consistent most probable modes: the same minADE, hotel's test Col-I down to 0.0 %
    # (from 4.0 %), and a CVM-S row with the same rule beside the other two.
    scene = sgm.evaluate("hotel", data_dir=data, scene_modes=True)
    plain = sgm.evaluate("hotel", data_dir=data)
    assert scene["method"].endswith("+ scene modes")
    assert scene["scenes"]["hotel"]["min_ade"] == plain["scenes"]["hotel"]["min_ade"]
    assert plain["scenes"]["hotel"]["collisions"]["col_i"] > 0.03
    assert scene["scenes"]["hotel"]["collisions"]["col_i"] < 0.005
    assert [b["method"].endswith("+ scene modes") for b in scene["baselines"]] == [False, False, True]
    # The minimum-risk most probable mode: the plain table's medoid becomes the most probable
    # mode; with both rules the CVM-S row is named for both.
    risk = sgm.evaluate("hotel", data_dir=data, compare=False, min_risk=True)
    hotel, plain_hotel = risk["scenes"]["hotel"], plain["scenes"]["hotel"]
    assert hotel["min_ade"] == plain_hotel["min_ade"]
    assert hotel["ade"] == plain_hotel["medoid_ade"] != plain_hotel["ade"]
    both = sgm.evaluate("hotel", data_dir=data, scene_modes=True, min_risk=True)
    assert both["baselines"][-1]["method"] == "CVM-S (K=20) + min-risk + scene modes"
    with pytest.raises(ValueError, match="constant-velocity weight"):
        sgm.evaluate("hotel", data_dir=data, min_risk=True, cv_weight=-1.0)


def test_sdd_windows_are_the_csv_in_meters_and_score_in_pixels():
    data = require_data()
    positions, mask, scale = sgm.windows("sdd", data_dir=data)
    # Every trajectory of test.csv is one agent of one window (min_agents = 1).
    rows = np.genfromtxt(Path(data) / "sdd" / "test.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert int(mask.sum()) == len(rows) // 20
    meters = np.genfromtxt(Path(data) / "sdd" / "meters_per_pixel.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    per_pixel = {r["scene"]: r["meters_per_pixel_A"] for r in meters}
    blocks = {}  # first pixel -> the 20-row blocks (tracks) that start there
    for b in range(len(rows) // 20):
        block = rows[20 * b : 20 * (b + 1)]
        key = (round(float(block["x"][0]), 2), round(float(block["y"][0]), 2))
        blocks.setdefault(key, []).append(block)
    # Each window's first agent, divided by its scale, is a 20-row block of the CSV in pixels,
    # and the scale is that block's scene's meters per pixel (column A).
    for w in range(len(mask)):
        px = positions[w, 0].astype(np.float64) / scale[w]
        same = [
            b
            for b in blocks[(round(px[0, 0], 2), round(px[0, 1], 2))]
            if np.abs(px[:, 0] - b["x"]).max() < 1e-2 and np.abs(px[:, 1] - b["y"]).max() < 1e-2
        ]
        assert same, w
        # The loader keeps the scale as f32.
        assert any(abs(scale[w] / per_pixel[b["scene"][0]] - 1) < 1e-6 for b in same), (w, scale[w])
    # minADE in pixels: the model's forecast in meters over the window's scale.
    dt, t_obs, t_pred, k = sgm.Predictor("sdd").grid
    paths, _ = sgm.predict("sdd", positions[:, :, :t_obs], mask)
    err = np.linalg.norm(paths - positions[:, :, None, t_obs:], axis=-1).mean(axis=-1)
    min_ade_px = (err.min(axis=-1) / scale[:, None])[mask].mean()
    scores = sgm.evaluate("sdd", data_dir=data, compare=False)
    assert abs(scores["average"]["min_ade"] - min_ade_px) < 1e-3, (scores["average"], min_ade_px)

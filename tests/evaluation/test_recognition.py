"""The recognition protocol: invariant inputs, metric oracles, the classifier and its cache, and both text
benchmarks end to end on Bandai-Namco with a tiny text checkpoint."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from mofusion.evaluation import recognition as R
from mofusion.skeleton import canonical_skeleton
from tests.conftest import shared_path

SK = canonical_skeleton()


def _clip(kind: str, N: int = 90, seed: int = 0, fps: float = 30.0, noise: float = 0.003) -> np.ndarray:
    """Rest pose either gliding forward ("walk", 1.2 m/s) or raising and lowering the whole body ("bob")."""
    rng = np.random.default_rng(seed)
    rest = SK.rest_positions() - [0, SK.rest_positions()[:, 1].min(), 0]
    t = np.arange(N)[:, None] / fps
    x = np.repeat(rest[None], N, 0) + rng.normal(0, noise, (N, SK.num_joints, 3))
    if kind == "walk":
        x[..., 2] += 1.2 * t
    else:
        x[..., 1] += 0.2 * np.sin(2 * np.pi * t)
    return x


def test_classifier_inputs_ignore_the_heading_and_the_place():
    x = _clip("walk", noise=0.0)
    rot = Rotation.from_euler("y", 73, degrees=True).as_matrix()
    moved = x @ rot.T + [3.0, 0.0, -2.0]
    a, b = R.classifier_inputs(x, SK), R.classifier_inputs(moved, SK)
    assert a.shape == (90, 3 * SK.num_joints + 3)
    assert torch.allclose(a, b, atol=1e-4)
    # the root's forward speed in the facing frame: 1.2 m/s; no yaw rate
    assert torch.allclose(a[:, -3:], torch.tensor([0.0, 1.2, 0.0]).expand(90, 3), atol=0.01)  # rest pose faces +Z within 0.3 deg


def test_frechet_distance_matches_the_closed_form():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(400, 4)) @ rng.normal(size=(4, 4))
    c, m = 1.5, np.array([1.0, -2.0, 0.5, 0.0])
    b = c * a + m  # cov_b = c^2 cov_a: sqrt(cov_a cov_b) = c cov_a
    expect = ((a.mean(0) - b.mean(0)) ** 2).sum() + (1 - c) ** 2 * np.trace(np.cov(a, rowvar=False))
    assert R.frechet_distance(a, b) == pytest.approx(expect, rel=1e-6)
    assert R.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)


def test_pairwise_distance_accuracy_and_paired_difference_by_hand():
    f = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 4.0]])
    assert R.mean_pairwise_distance(f) == pytest.approx((5 + 4 + 3) / 3)
    truth_c, truth_s = np.array(["walk", "run"]), np.array(["old", "young"])
    q = np.array([0, 0, 1, 1])
    feats = np.random.default_rng(0).normal(size=(4, 2))
    a = R.Scored(q, np.array(["p0", "p0", "p1", "p1"]), feats, np.array(["walk", "walk", "run", "walk"]),
                 np.array(["old", "young", "young", "young"]))
    b = R.Scored(q, a.prompt, feats, np.array(["run", "run", "walk", "walk"]), a.style)
    row = R.summarize(a, a, truth_c, truth_s, boots=20)
    assert row["content_acc"] == 0.75 and row["style_acc"] == 0.75 and row["fid"] == pytest.approx(0.0, abs=1e-6)
    assert row["multimodality"] == pytest.approx(np.mean([np.linalg.norm(feats[0] - feats[1]),
                                                          np.linalg.norm(feats[2] - feats[3])]))
    d = R.paired_difference(a, b, truth_c, truth_s, boots=50)
    assert d["content"]["diff"] == pytest.approx(0.75) and d["style"]["diff"] == 0.0
    assert R.window_frames(301, 5.12) == (65, 154) and R.window_frames(40, 5.12) == (17, 39)


def test_the_bootstrap_resamples_prompts_so_takes_of_one_pair_move_together():
    prompts = ["a", "a", "a", "b", "c", "c"]
    clusters = R.prompt_clusters(prompts)
    assert clusters.tolist() == [0, 0, 0, 1, 2, 2]
    assert R.prompt_clusters(["x", "y", "z"]).tolist() == [0, 1, 2]
    rng, ref = np.random.default_rng(3), np.random.default_rng(3)
    for draw in R.bootstrap_draws(rng, clusters, 20):
        picks = ref.integers(0, 3, 3)  # the same generator state: the clusters drawn
        assert draw.tolist() == [q for c in picks for q in np.flatnonzero(clusters == c)]
    # one clip per prompt: exactly the draws of the clip bootstrap
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert all(np.array_equal(d, b.integers(0, 7, 7)) for d in R.bootstrap_draws(a, np.arange(7), 5))
    # 6 prompts x 3 takes whose samples are all right (prompts 0-2) or all wrong (3-5): resampling takes
    # as if independent understates the spread; resampling prompts gives the wider interval
    n_p, takes = 6, 3
    query = np.repeat(np.arange(n_p * takes), 2)
    truth_c = np.array(["walk"] * (n_p * takes))
    truth_s = np.array(["old"] * (n_p * takes))
    right = np.repeat(np.arange(n_p * takes) < 3 * takes, 2)
    feats = np.random.default_rng(0).normal(size=(len(query), 2))
    prompt = np.array([f"p{q // takes}" for q in query])
    good = R.Scored(query, prompt, feats, np.where(right, "walk", "run"), np.array(["old"] * len(query)))
    bad = R.Scored(query, prompt, feats, np.array(["run"] * len(query)), good.style)
    cl = R.prompt_clusters([f"p{q // takes}" for q in range(n_p * takes)])
    by_clip = R.summarize(good, good, truth_c, truth_s, boots=400)
    by_prompt = R.summarize(good, good, truth_c, truth_s, boots=400, clusters=cl)
    assert by_clip["content_acc"] == by_prompt["content_acc"] == 0.5
    width = lambda ci: ci[1] - ci[0]
    assert width(by_prompt["content_acc_ci"]) > 1.3 * width(by_clip["content_acc_ci"])
    d_clip = R.paired_difference(good, bad, truth_c, truth_s, boots=400)
    d_prompt = R.paired_difference(good, bad, truth_c, truth_s, boots=400, clusters=cl)
    assert d_clip["content"]["diff"] == d_prompt["content"]["diff"] == pytest.approx(0.5)
    assert width(d_prompt["content"]["ci"]) > 1.3 * width(d_clip["content"]["ci"])
    with pytest.raises(ValueError, match="one id per test clip"):
        R.summarize(good, good, truth_c, truth_s, boots=2, clusters=cl[:-1])


def test_classifier_learns_is_cached_and_scores_only_the_scored_labels(tmp_path, monkeypatch):
    train = [R.LabelledClip(f"{k}{i}", _clip(k, seed=i), k, "s" + k, f"a person {k}s", k != "extra")
             for i in range(6) for k in ("walk", "bob")]
    train += [R.LabelledClip(f"x{i}", _clip("walk", seed=50 + i), "extra", "sx", "x", False) for i in range(3)]
    cfg = R.ClassifierConfig(steps=60, hidden=32, batch_size=16)
    rec = R.train_classifier(train, SK, cfg, cache_dir=tmp_path, progress=False)
    assert rec.contents == ["bob", "extra", "walk"] and rec.scored_contents == ["bob", "walk"]
    test = [_clip("walk", seed=99), _clip("bob", seed=98)]
    f, c, s = rec(test)
    assert f.shape == (2, cfg.emb_dim) and list(c) == ["walk", "bob"]  # "extra" is never predicted
    assert len(list(tmp_path.glob("classifier-*.pt"))) == 1
    calls, inputs = [], R.classifier_inputs
    monkeypatch.setattr(R, "classifier_inputs", lambda j, *a, **k: calls.append(len(j)) or inputs(j, *a, **k))
    again = R.train_classifier(train, SK, cfg, cache_dir=tmp_path, progress=False)  # the cache: no training
    assert calls == [2]  # a cached classifier reads no training clip's inputs (one 2-frame probe of the width)
    monkeypatch.undo()
    assert np.allclose(again(test)[0], f)
    other = R.classifier_key(train[:-1], cfg)
    assert other != rec.meta["key"]  # other clips, another entry


@pytest.fixture
def text_ckpt(tiny_text_ckpt):
    return tiny_text_ckpt


def _script(name: str):
    """A benchmark script as a module (``main(argv)``)."""
    import importlib.util

    from tests.conftest import REPO

    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_recognition_benchmark_end_to_end(tmp_path, text_ckpt):
    shared_path("bandai-namco", "dataset-2")
    bench = _script("text_recognition")
    out = tmp_path / "rec.md"
    assert bench.main(["--split", "bandai_compositional", "--ckpt", f"tiny={text_ckpt}", "--k", "2", "--steps", "2",
                       "--guidance", "2", "--contrast", "0,1", "--style-contrast", "0,0.5", "--contrast-span", "0-1,0.5-1",
                       "--classifier-steps", "3",
                       "--limit", "3", "--boots", "5",
                       "--classifier-cache", str(tmp_path / "cls"), "--log-dir", str(tmp_path / "logs"),
                       "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert set(res["rows"]) == {"real", "mean motion", "retrieval", "tiny w=0", "tiny w=2", "tiny w=2 c=1",
                                "tiny w=2 c=1@0.5-1", "tiny w=2 s=0.5", "tiny w=2 c=1 s=0.5", "tiny w=2 c=1@0.5-1 s=0.5"}
    assert set(res["validation"]["tiny"]) == {"w=2", "w=2 c=1", "w=2 c=1@0.5-1", "w=2 s=0.5", "w=2 c=1 s=0.5",
                                              "w=2 c=1@0.5-1 s=0.5"}
    assert res["chosen_contrast"]["tiny"] in (0, 1) and res["chosen_style_contrast"]["tiny"] in (0, 0.5)
    assert res["chosen_spans"]["tiny"]["contrast"] in ([0, 1], [0.5, 1])
    assert res["test_clips"] == 3 and res["rows"]["tiny w=2"]["samples"] == 6
    assert res["chance"] == {"content": 0.1, "style": pytest.approx(1 / 7)}
    assert res["chosen"]["tiny"] == 2.0 and "(chosen)" in out.read_text()
    conf, md = res["confusions"]["tiny"], out.read_text()  # per held-out prompt, its recognised contents
    assert conf and "makes of each prompt" in md and all(f"| {p} | " in md for p in conf)
    # no held-out pair's clip that the evaluator trained on is scored: takes 004-006 only
    assert res["dropped_seen"] == 21
    rows = list(csv.DictReader(open(tmp_path / "logs" / "csv" / "text_recognition-bandai_compositional" / "version_0"
                                    / "metrics.csv")))
    assert "text_recognition/bandai_compositional/retrieval/content_acc" in rows[0]


def test_recognition_benchmark_with_prior_merges_chooses_a_checkpoint_on_validation(tmp_path, text_ckpt):
    shared_path("bandai-namco", "dataset-2")
    bench = _script("text_recognition")
    out, other = tmp_path / "rec.md", tmp_path / "other.ckpt"
    shutil.copy(text_ckpt, other)  # a second checkpoint; the prior itself is scored but never merged with itself
    assert bench.main(["--split", "bandai_compositional", "--ckpt", f"tiny={other}", "--ckpt", f"prior={text_ckpt}",
                       "--wise-prior", str(text_ckpt), "--alphas", "0.5", "--k", "1", "--steps", "2", "--guidance", "2", "--classifier-steps", "3",
                       "--limit", "2", "--boots", "5", "--classifier-cache", str(tmp_path / "cls"), "--loggers", "none",
                       "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert set(res["chosen"]) == {"tiny", "prior", "tiny a=0.5"} and (tmp_path / "merged" / "tiny_wise0.5.ckpt").is_file()
    best = res["best_on_validation"]
    assert res["validation_score"][best] == max(res["validation_score"].values())
    assert res["validation_score"][best] == pytest.approx(sum(res["validation"][best]["w=2"][k]
                                                              for k in ("content_acc", "style_acc")))
    assert f"Best on validation over the 3 checkpoints: {best}, w=2" in out.read_text()
    with pytest.raises(SystemExit, match="--alphas 2: comma-separated numbers in"):
        bench.main(["--split", "bandai_compositional", "--ckpt", str(text_ckpt), "--wise-prior", str(text_ckpt),
                    "--alphas", "2", "--out", str(out)])


def test_contrast_spans_parse_sweep_and_name_their_rows():
    from mofusion.evaluation.text_benchmark import (BenchmarkOptions, chosen_setting, parse_spans, row_name,
                                                    setting_grid)

    assert parse_spans("0-1, 0.5-1,") == [(0.0, 1.0), (0.5, 1.0)] and parse_spans("") == [(0.0, 1.0)]
    for bad in ("0.5", "1-0.5", "0-2", "a-b", "0.5-0.5"):
        with pytest.raises(ValueError, match=f"--style-contrast-span '{bad}'"):
            parse_spans(bad, "--style-contrast-span")
    opts = BenchmarkOptions(guidance=[4.0], contrast=[0.0, 1.0], style_contrast=[0.5],
                            contrast_span=[(0.0, 1.0), (0.5, 1.0)], style_contrast_span=[(0.0, 0.5)])
    grid = setting_grid(opts)
    # a zero scale takes the full span alone: its span would change nothing
    assert grid == [(4.0, 0.0, 0.5, (0.0, 1.0), (0.0, 0.5)), (4.0, 1.0, 0.5, (0.0, 1.0), (0.0, 0.5)),
                    (4.0, 1.0, 0.5, (0.5, 1.0), (0.0, 0.5))]
    assert [row_name("m", *st) for st in grid] == ["m w=4 s=0.5@0-0.5", "m w=4 c=1 s=0.5@0-0.5",
                                                   "m w=4 c=1@0.5-1 s=0.5@0-0.5"]
    assert row_name("m", 4.0, 1.0) == "m w=4 c=1"  # the full span is not named
    # results written before spans (or style contrast) existed read as full spans
    old = {"chosen": {"m": 4.0}, "chosen_contrast": {"m": 1.0}}
    assert chosen_setting(old, "m") == (4.0, 1.0, 0.0, (0.0, 1.0), (0.0, 1.0))


def test_content_confusions_count_each_prompts_recognised_contents():
    from mofusion.evaluation.text_benchmark import content_confusions

    s = R.Scored(np.array([0, 0, 0, 1, 1]), np.array(["a person walks"] * 3 + ["a person runs"] * 2), np.zeros((5, 2)),
                 np.array(["walk", "run", "run", "run", "run"]), np.array(["normal"] * 5))
    got = content_confusions(s)
    assert got == {"a person walks": {"run": pytest.approx(2 / 3), "walk": pytest.approx(1 / 3)},
                   "a person runs": {"run": 1.0}}
    assert list(got["a person walks"]) == ["run", "walk"]  # most frequent first


def test_a_phrased_checkpoint_is_prompted_with_phrases(tiny_text_ckpt, monkeypatch):
    from mofusion.data.sources.bandai import prompt
    from mofusion.evaluation import text2motion as t2m
    from mofusion.evaluation.text_benchmark import sentence_mode
    from mofusion.stages.checkpoint import load_stage

    module = load_stage(tiny_text_ckpt)
    assert sentence_mode(module) == "full"  # trained on the built-in corpus: no Bandai-Namco options
    module.hparams["run_config"]["data"]["sources"]["bandai"] = {"sentences": "phrased"}
    assert sentence_mode(module) == "phrased"
    seen = []
    real = module.sample
    monkeypatch.setattr(module, "sample", lambda *a, **k: seen.append(k) or real(*a, **k))
    labels = {"a person walks in an elderly way": ("walk", "elderly"), "a person runs sadly": ("run", "sad")}
    m = t2m.ModelMethod(module, 2.0, steps=2, bf16=False, prompt_of=lambda p: prompt(*labels[p], "phrased"),
                        contrast_of=lambda p: prompt(None, labels[p][1], "phrased"), contrast=1.0,
                        style_contrast_of=lambda p: prompt(labels[p][0], None, "phrased"), style_contrast=0.5)
    out = m.generate(list(labels), [9, 9], seed=0)
    assert [o.shape for o in out] == [(9, 22, 3)] * 2
    assert seen[0]["text"] == ["a person walks | in an elderly way", "a person runs | sadly"]
    assert seen[0]["contrasts"] == [(["a person moves | in an elderly way", "a person moves | sadly"], 1.0, (0.0, 1.0)),
                                    (["a person walks", "a person runs"], 0.5, (0.0, 1.0))]
    # each contrast's span of steps goes with it
    m = t2m.ModelMethod(module, 2.0, steps=2, bf16=False, prompt_of=m.prompt_of, contrast_of=m.contrast_of, contrast=1.0,
                        style_contrast_of=m.style_contrast_of, style_contrast=0.5, contrast_span=(0.5, 1.0),
                        style_contrast_span=(0.0, 0.5))
    m.generate(list(labels), [9, 9], seed=0)
    assert [c[2] for c in seen[-1]["contrasts"]] == [(0.5, 1.0), (0.0, 0.5)]


def test_temos_benchmark_with_model_and_retrieval_rows(tmp_path, text_ckpt):
    shared_path("bandai-namco", "dataset-2")
    bench = _script("text2motion")
    out = tmp_path / "t2m.md"
    assert bench.main(["--ckpt", f"tiny={text_ckpt}", "--k", "2", "--steps", "2", "--limit", "2",
                       "--log-dir", str(tmp_path / "logs"), "--out", str(out)]) == 0
    text = out.read_text()
    assert "| mean motion | @1 |" in text and "| retrieval | @2 |" in text and "| tiny w=2.5 | @2 |" in text


def test_the_compositional_split_holds_out_pairs_whose_parts_still_train():
    import fnmatch

    from mofusion.data.splits import load_split_file

    cfg = shared_path("bandai-namco", "dataset-2", "cfg")
    contents = [c.removeprefix("dataset-2_") for c in (cfg / "content_label.txt").read_text().split()]
    styles = [s.removeprefix("dataset-2_") for s in (cfg / "style_label.txt").read_text().split()]
    comp = load_split_file("bandai_compositional")
    ids = [f"dataset-2_{c}_{s}_{t:03d}" for c in contents for s in styles for t in range(1, 7)]
    held = {tuple(i.split("_")[1:3]) for i in ids if any(fnmatch.fnmatchcase(i, g) for g in comp["test"])}
    assert len(held) == 7 and len({s for _, s in held}) == 7 and len({c for c, _ in held}) == 7
    train_pairs = {(c, s) for c in contents for s in styles} - held
    for c, s in held:  # every held-out content and style trains in other pairs
        assert any(tc == c for tc, _ in train_pairs) and any(ts == s for _, ts in train_pairs)
    # the pretraining's hold-out covers both splits' test clips
    pre = load_split_file("bandai_text_pretrain")
    std = load_split_file("bandai")
    for i in ids:
        if any(fnmatch.fnmatchcase(i, g) for g in comp["test"] + std["test"]):
            assert any(fnmatch.fnmatchcase(i, g) for g in pre["test"]), i


def test_the_cv_pretraining_holds_out_the_compositional_validation_pairs_too():
    """bandai_text_pretrain_cv: what bandai_text_pretrain holds out, and bandai_compositional_cv's validation
    pairs, every take, so no stage trains on a sentence that validation or test scores."""
    import fnmatch
    import itertools

    from mofusion.data.splits import load_split_file

    cv, pre, pre_cv = (load_split_file(n) for n in ("bandai_compositional_cv", "bandai_text_pretrain",
                                                     "bandai_text_pretrain_cv"))
    contents = ["walk", "walk-turn-left", "walk-turn-right", "run", "wave-left-hand", "wave-right-hand",
                "wave-both-hands", "raise-up-left-hand", "raise-up-right-hand", "raise-up-both-hands"]
    styles = ["normal", "active", "elderly", "exhausted", "feminine", "masculine", "youthful"]
    ids = [f"dataset-2_{c}_{s}_{t:03d}" for c, s, t in itertools.product(contents, styles, range(1, 7))]

    def held(i, globs):
        return any(fnmatch.fnmatchcase(i, g) for g in globs)

    cv_val = [i for i in ids if held(i, cv["val"])]
    assert len({tuple(i.split("_")[1:3]) for i in cv_val}) == 7
    for i in ids:
        assert held(i, pre_cv["test"]) == (held(i, pre["test"]) or held(i, cv["val"])), i
    assert pre_cv["val"] == pre["val"]

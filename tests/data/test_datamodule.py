"""MotionDataModule: splits, exclusions, shards, windows, conditions and determinism."""

from __future__ import annotations

import json
import re

import lightning as L
import numpy as np
import pytest
import torch

from mofusion.data.batch import MotionBatch
from mofusion.data.config import compose_data
from mofusion.data.datamodule import MotionDataModule, StepSampler
from mofusion.data.source import DataError
from tests.conftest import shared_path
from tests.data.test_sources import _amass_arrays, _canonical_clip


def _dm(tmp_path, select="builtin", overrides=(), rank=None):
    cfg = compose_data(select, [f"cache_dir={tmp_path / 'cache'}", "prepare_workers=0", *overrides])
    dm = MotionDataModule(cfg)
    if rank is not None:
        dm._rank = lambda: rank
    dm.setup("fit")
    return dm


@pytest.fixture(scope="module")
def builtin_dm(tmp_path_factory):
    return _dm(tmp_path_factory.mktemp("b"), overrides=["builtin.num_clips=140", "batch_size=8"])


def test_batches_are_typed_and_windows_respect_lengths(builtin_dm):
    dm = builtin_dm
    ds = dm.train_dataset()
    lengths = {c.id: c.length for p in dm.pools["train"] for c in (p.corpus.clips[i] for i in p.clips)}
    seen_w = set()
    for step in range(40):
        b = ds[step]
        assert isinstance(b, MotionBatch) and b.features.shape[0] == 8 and b.features.shape[2] == 204
        w = b.num_frames
        seen_w.add(w)
        assert 8 <= w <= 512 and b.mask.all() and b.skeleton == "canonical" and b.fps == 12.5
        assert all(lengths[c] >= w for c in b.clip_id)
        assert all(s + w <= lengths[c] for c, s in zip(b.clip_id, b.start.tolist()))
        assert b.conditions.text is not None and len(b.conditions.text) == 8
    assert len(seen_w) > 10  # the length is drawn per batch


def test_same_step_same_batch_and_resume(tmp_path, builtin_dm):
    a = builtin_dm.train_dataset()[123]
    dm2 = _dm(tmp_path, overrides=["builtin.num_clips=140", "batch_size=8"])
    b = dm2.train_dataset()[123]
    assert torch.equal(a.features, b.features) and a.clip_id == b.clip_id
    assert list(StepSampler(3, start=10)) == [10, 11, 12]
    dm2.start_step = 50
    loader = dm2.train_dataloader()
    first = next(iter(loader))
    assert torch.equal(first.features, dm2.train_dataset()[50].features)


def test_normaliser_is_fitted_on_training_clips(builtin_dm):
    dm = builtin_dm
    x = torch.cat([torch.from_numpy(np.array(p.corpus.clip_features(i))) for p in dm.pools["train"] for i in p.clips])
    z = dm.normalizer.normalize(x)
    assert z.mean(0).abs().max() < 1e-3
    wide = dm.normalizer.std > 2 * dm.normalizer.std_floor
    assert torch.allclose(z.std(0)[wide], torch.ones(int(wide.sum())), atol=1e-2)
    state = dm.state_dict()
    dm2 = MotionDataModule(dm.cfg)
    dm2.load_state_dict(state)
    assert torch.equal(dm2.normalizer.mean, dm.normalizer.mean)


def test_train_frames_are_the_normalised_training_clips(builtin_dm):
    dm = builtin_dm
    x = torch.cat([torch.from_numpy(np.array(p.corpus.clip_features(i))) for p in dm.pools["train"] for i in p.clips])
    z = dm.train_frames()
    assert z.shape == x.shape and dm.normalizer.count == x.shape[0]  # every training frame (1 shard here)
    assert torch.allclose(z.mean(0), dm.normalizer.normalize(x).mean(0), atol=1e-4)
    few = dm.train_frames(max_frames=100)  # clips evenly spaced over the list, at most 100 frames
    assert 0 < few.shape[0] <= 100 and few.shape[1] == x.shape[1]


def test_splits_hold_out_whole_clips(builtin_dm):
    ids = {s: {p.corpus.clips[i].id for p in builtin_dm.pools[s] for i in p.clips} for s in ("train", "val", "test")}
    assert ids["test"] and ids["val"] and not (ids["train"] & ids["test"]) and not (ids["train"] & ids["val"])
    ds = builtin_dm.train_dataset()
    drawn = {c for k in range(60) for c in ds[k].clip_id}
    assert drawn <= ids["train"]


def test_ddp_shards_are_disjoint(tmp_path):
    shards = [_dm(tmp_path, overrides=["builtin.num_clips=70"], rank=(r, 2)) for r in (0, 1)]
    sets = [{p.corpus.clips[i].id for p in dm.pools["train"] for i in p.clips} for dm in shards]
    assert sets[0] and sets[1] and not (sets[0] & sets[1])
    full = _dm(tmp_path, overrides=["builtin.num_clips=70"], rank=(0, 1))
    assert sets[0] | sets[1] == {p.corpus.clips[i].id for p in full.pools["train"] for i in p.clips}
    drawn = {c for k in range(30) for c in shards[1].train_dataset()[k].clip_id}
    assert drawn <= sets[1]


def test_clip_mode_buckets_and_pads(tmp_path):
    dm = _dm(tmp_path, overrides=["builtin.num_clips=70", "mode=clip", "batch_size=4", "max_frames=64"])
    loader = dm.test_dataloader()
    prev = 0
    for b in loader:
        n = b.mask.sum(1)
        assert int(n.max()) == b.num_frames <= 64 and int(n.min()) >= prev
        prev = int(n.max())
        assert torch.all(b.features[~b.mask] == 0)


def test_music_windows_follow_the_motion(tmp_path):
    dm = _dm(tmp_path, overrides=["builtin.num_clips=56", "builtin.kinds=[dance]", "batch_size=4"])
    corpus = dm.corpora["builtin"]
    b = dm.train_dataset()[0]
    cond = b.conditions
    sr = cond.sample_rate
    assert sr == 22050 and cond.music.shape[0] == 4
    assert cond.music.shape[1] == round(b.num_frames / b.fps * sr)
    from mofusion.formats.audio import read_audio

    for k in range(4):
        wav, _ = read_audio(corpus.path / "audio" / f"{b.clip_id[k]}.wav")
        a = round(int(b.start[k]) / b.fps * sr)
        seg = wav[a: a + cond.music.shape[1]]
        valid = cond.music_mask[k]
        assert valid.sum() > 0.9 * valid.numel()  # dance clips have their track over the whole window
        assert torch.allclose(cond.music[k][valid][: len(seg)], torch.from_numpy(seg)[: int(valid.sum())], atol=1e-4)


def test_music_features_are_frame_aligned_with_the_motion(tmp_path):
    """data.music_features: AIST++ features per motion frame; every kick of the built-in dances (their beats,
    labels["beats"], in seconds of the clip's track) has an onset peak within one frame and a beat within 1.5, in window
    coordinates: the clips keep their song's tempo (music_bpm), where the beat tracker starts, and the
    beats' phase is checked on the low band (librosa alone locks onto the off-beat clicks of most of them)."""
    from mofusion.formats.music import MUSIC_FEATURES_VERSION

    dm = _dm(tmp_path, overrides=["builtin.num_clips=24", "builtin.kinds=[dance]", "batch_size=4",
                                  "music_features=true", "min_frames=40"])
    corpus = dm.corpora["builtin"]
    b = dm.train_dataset()[0]
    cond = b.conditions
    assert cond.music_features.shape == (4, b.num_frames, 35) and cond.music_features_mask.shape == (4, b.num_frames)
    assert (corpus.path / f"music_features-v{MUSIC_FEATURES_VERSION}.npz").exists()  # computed once, kept
    dances = [c for c in corpus.clips if c.music_start >= 0]
    assert dances and all(c.music_bpm == pytest.approx(float(c.labels["bpm"]), abs=1e-3) for c in dances)
    checked = 0
    for k in range(4):
        rec = next(c for c in corpus.clips if c.id == b.clip_id[k])
        truth = (np.array([float(x) for x in rec.labels["beats"].split()]) - rec.music_offset) * b.fps - int(b.start[k])
        onsets = np.flatnonzero(cond.music_features[k, :, 33].numpy())
        beats = np.flatnonzero(cond.music_features[k, :, 34].numpy())
        assert cond.music_features_mask[k].float().mean() > 0.9 and len(onsets) and len(beats)
        for t in truth[(truth >= 2) & (truth <= b.num_frames - 3)]:
            assert np.abs(onsets - t).min() <= 1.0, (b.clip_id[k], t, onsets)
            # the tracker's own jitter (a frame at 30 fps) plus the nearest 12.5 fps frame; an off-beat is
            # half a period away, at least 2.7 frames at the training tempos (at most 140 bpm)
            assert np.abs(beats - t).min() <= 1.5, (b.clip_id[k], t, beats)
            checked += 1
    assert checked >= 4
    sub = cond.select([2, 0])
    assert torch.equal(sub.music_features[1], cond.music_features[0]) and sub.has("music").all()
    plain = _dm(tmp_path, overrides=["builtin.num_clips=24", "builtin.kinds=[dance]", "batch_size=4"])
    assert plain.train_dataset()[0].conditions.music_features is None  # off by default: nothing computed


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(DataError, match="bogus.*valid keys.*num_clips"):
        compose_data("builtin", ["data.bogus=1"])
    with pytest.raises(DataError, match="batch_size"):
        compose_data("builtin", ["batch_size=many"])
    with pytest.raises(DataError, match="unknown data key 'bogus'; data-module keys"):
        compose_data("builtin,bandai", ["bogus=1"])
    with pytest.raises(DataError, match="skeleton=native reads one source"):
        compose_data("builtin,bandai", ["skeleton=native"])
    cfg = compose_data("bandai", ["data.skeleton=native", "data.fps=30", "data.root=/x"])
    assert cfg.skeleton == "native" and cfg.fps == 30.0 and cfg.sources["bandai"].root == "/x"


def test_lightning_consumes_the_batches(tmp_path, builtin_dm):
    class Probe(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.lin = torch.nn.Linear(204, 1)
            self.shapes = []

        def training_step(self, batch, _):
            assert isinstance(batch, MotionBatch)
            self.shapes.append(tuple(batch.features.shape))
            return self.lin(batch.features).mean()

        def validation_step(self, batch, _):
            assert isinstance(batch, MotionBatch)

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    probe = Probe()
    trainer = L.Trainer(max_steps=3, limit_val_batches=2, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, default_root_dir=tmp_path, accelerator="cpu",
                        use_distributed_sampler=False)
    trainer.fit(probe, datamodule=builtin_dm)
    assert len(probe.shapes) == 3


@pytest.fixture(scope="module")
def kit_ids():
    root = shared_path("kit-ml", "annotations")
    ann = json.loads((root / "annotations.json").read_text())
    split = {s: (root / "splits" / f"{s}.txt").read_text().split() for s in ("train", "val", "test")}
    return ann, split


@pytest.mark.shared_data
def test_kit_exclusion_reaches_amass(tmp_path, kit_ids):
    ann, split = kit_ids
    m = _canonical_clip("walk")
    poses, trans = _amass_arrays(m)
    chosen = {"train": split["train"][:3], "val": split["val"][:2], "test": split["test"][:2]}
    root = tmp_path / "amass"
    for s, ids in chosen.items():
        for kid in ids:
            p = root / (ann[kid]["path"] + ".npz")
            p.parent.mkdir(parents=True, exist_ok=True)
            np.savez(p, poses=poses, trans=trans, mocap_framerate=np.array(30.0))
    dm = _dm(tmp_path, select="amass", overrides=[f"amass.root={root}", "batch_size=8", "val_fraction=0"])
    train_ids = {p.corpus.clips[i].id for p in dm.pools["train"] for i in p.clips}
    assert train_ids == {ann[k]["path"] for k in chosen["train"]}
    ds = dm.train_dataset()
    drawn = {c for k in range(50) for c in ds[k].clip_id}
    banned = {ann[k]["path"] for k in chosen["val"] + chosen["test"]}
    assert drawn and not (drawn & banned)


@pytest.mark.shared_data
@pytest.mark.slow
def test_bandai_split_file(bandai_cache_root):
    shared_path("bandai-namco")
    dm = _dm(bandai_cache_root, select="bandai", overrides=["batch_size=16"])
    ids = {s: [p.corpus.clips[i].id for p in dm.pools[s] for i in p.clips] for s in ("train", "val", "test")}
    assert len(ids["test"]) == 70 and all(re.fullmatch(r"dataset-2_.+_006", c) for c in ids["test"])
    assert len(ids["val"]) == 70 and all(c.endswith("_005") and c.startswith("dataset-2") for c in ids["val"])
    pairs = {tuple(c.split("_")[1:3]) for c in ids["test"]}
    assert len(pairs) == 70  # one per (content, style)
    assert len(ids["train"]) == 594 - 140
    held = set(ids["test"]) | set(ids["val"])
    ds = dm.train_dataset()
    assert not ({c for k in range(100) for c in ds[k].clip_id} & held)


def test_lightning_epochs_continue_the_stream(tmp_path):
    """Across epochs (and on resume) the loader draws batch k at step k, never a replay."""
    dm = _dm(tmp_path, overrides=["builtin.num_clips=70", "batch_size=4", "steps_per_epoch=3"])
    seen = []

    class Probe(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.lin = torch.nn.Linear(204, 1)

        def training_step(self, batch, _):
            seen.append((batch.clip_id, batch.start.tolist()))
            return self.lin(batch.features).mean()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    trainer = L.Trainer(max_steps=7, limit_val_batches=0, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, default_root_dir=tmp_path, accelerator="cpu",
                        use_distributed_sampler=False)
    trainer.fit(Probe(), datamodule=dm)
    ds = dm.train_dataset()
    assert seen == [(ds[k].clip_id, ds[k].start.tolist()) for k in range(7)]


def test_normaliser_sees_exactly_the_training_clips(tmp_path):
    dm = _dm(tmp_path, overrides=["builtin.num_clips=70", "val_fraction=0.3"])
    frames = sum(int(p.lengths.sum()) for p in dm.pools["train"])
    assert dm.normalizer.count == frames


def test_clip_mode_music_mask_follows_each_clip(tmp_path):
    dm = _dm(tmp_path, overrides=["builtin.num_clips=70", "builtin.kinds=[dance,walk]", "mode=clip",
                                  "batch_size=6", "max_frames=512"])
    for b in dm.test_dataloader():
        cond = b.conditions
        if cond.music is None:
            continue
        sr = cond.sample_rate
        for k in range(b.batch_size):
            if b.clip_id[k].startswith("dance"):
                real = round(int(b.mask[k].sum()) / b.fps * sr)
                # the track lasts until the last frame's time, one frame short of the window's nominal span
                assert real - sr / b.fps - 1 <= int(cond.music_mask[k].sum()) <= real
                assert not cond.music_mask[k, real:].any()
            else:
                assert not cond.music_mask[k].any()


def test_options_for_a_source_nobody_selected_are_an_error_not_dropped():
    """An experiment naming options for a source its data selection leaves out used to lose them silently."""
    from mofusion.data.config import compose_data
    from mofusion.errors import DataError

    with pytest.raises(DataError, match=r"options for \['builtin'\], which are not selected"):
        compose_data("bandai", [], base={"sources": {"builtin": {"num_clips": 5}, "bandai": {}}})
    cfg = compose_data("builtin,bandai", [], base={"sources": {"builtin": {"num_clips": 5}, "bandai": {"weight": 2.0}}})
    assert cfg.sources["builtin"].num_clips == 5 and cfg.sources["bandai"].weight == 2.0
    from mofusion.run.config import compose

    # data= on the command line picks the sources: the experiment's options for the others do not apply
    assert set(compose(["experiment=pretrain_joint", "data=builtin"]).data.sources) == {"builtin"}
    j = compose(["experiment=pretrain_joint"])
    assert set(j.data.sources) == {"builtin", "bandai"} and j.music.enabled and j.text.enabled

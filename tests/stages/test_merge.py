"""Weight-space merges (``mofusion merge``): the weighted mean of every shared floating tensor, the base's
stage and metadata, the sources recorded, and one-line errors for checkpoints that cannot be merged."""

from __future__ import annotations

import pytest
import torch

from mofusion.cli.main import main
from mofusion.errors import ConfigError
from mofusion.run.config import compose
from mofusion.run.text2motion import run_finetune_text2motion
from mofusion.stages.checkpoint import file_sha256, load_stage, read_checkpoint
from mofusion.stages.merge import merge_checkpoints, normalised_weights
from tests.stages.test_pretrain import TINY


def _finetune(init, tmp, name: str, steps: int = 2, *extra: str):
    """A tiny text-to-motion fine-tuning of ``init`` (``steps`` steps); its last checkpoint."""
    run = run_finetune_text2motion(compose([
        "experiment=finetune_text2motion", f"init_from={init}", *TINY, "data=builtin",
        f"data.cache_dir={tmp / 'cache'}", f"run.out_dir={tmp / 'runs'}", "trainer.precision=32-true",
        "trainer.enable_progress_bar=false", "run.plot=false", "logger=none", "data.max_frames=32",
        f"trainer.max_steps={steps}", f"trainer.val_check_interval={steps}", "optim.warmup_steps=1",
        f"run.name={name}", *extra]))
    return run / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="module")
def pair(tiny_text_ckpt, tmp_path_factory):
    """(a text pretraining checkpoint, a 2-step text-to-motion fine-tuning of it)."""
    return tiny_text_ckpt, _finetune(tiny_text_ckpt, tmp_path_factory.mktemp("merge"), "ft")


def test_merge_is_the_weighted_mean_of_shared_tensors_on_the_base(pair, tmp_path):
    pre, ft = pair
    out = tmp_path / "wise.ckpt"
    rep = merge_checkpoints([pre, ft], out, [1.0, 3.0])  # normalised: 0.25, 0.75
    a, b, m = read_checkpoint(pre), read_checkpoint(ft), read_checkpoint(out, expect="finetune_text2motion")
    assert [s["weight"] for s in rep.sources] == [0.25, 0.75] and rep.stage == "finetune_text2motion"
    assert m.meta["merged"]["sources"][0] == {"path": str(pre.resolve()), "sha256": file_sha256(pre),
                                              "stage": "pretrain", "weight": 0.25}
    assert m.meta["parent"] == b.meta["parent"] and m.meta["text_encoder"] == b.meta["text_encoder"]
    n_backbone = 0
    for k, v in b.state_dict.items():
        if k in a.state_dict and torch.is_floating_point(v):
            want = (0.25 * a.state_dict[k].double() + 0.75 * v.double()).to(v.dtype)
            assert torch.equal(m.state_dict[k], want), k
            n_backbone += k.startswith("backbone.")
        else:
            assert torch.equal(m.state_dict[k], v), k  # the base's own tensors and integer buffers, untouched
    assert n_backbone > 10 and rep.averaged >= n_backbone
    assert "feature_weight" in rep.kept  # a fine-tuning buffer the prior lacks
    # a fine-tuned denoiser that moved: the merge lies strictly between the two ends
    k = next(k for k in b.state_dict if k.startswith("backbone.denoiser.") and not torch.equal(a.state_dict[k], b.state_dict[k]))
    assert not torch.equal(m.state_dict[k], a.state_dict[k]) and not torch.equal(m.state_dict[k], b.state_dict[k])
    raw = torch.load(out, map_location="cpu", weights_only=False)
    assert "optimizer_states" not in raw and "lr_schedulers" not in raw
    module = load_stage(out, expect="finetune_text2motion")  # loads through the one reader
    k = next(k for k in b.state_dict if k.startswith("backbone.ema."))
    assert torch.equal(module.state_dict()[k], m.state_dict[k])


def test_the_ends_and_the_default_weights(pair, tmp_path):
    pre, ft = pair
    a, b = read_checkpoint(pre), read_checkpoint(ft)
    merge_checkpoints([pre, ft], tmp_path / "ft.ckpt", [0, 1])
    merge_checkpoints([pre, ft], tmp_path / "pre.ckpt", [1, 0])
    merge_checkpoints([pre, ft], tmp_path / "half.ckpt")
    at_ft, at_pre = read_checkpoint(tmp_path / "ft.ckpt"), read_checkpoint(tmp_path / "pre.ckpt")
    half = read_checkpoint(tmp_path / "half.ckpt")
    for k in b.state_dict:
        if k.startswith("backbone.") and torch.is_floating_point(b.state_dict[k]):
            assert torch.equal(at_ft.state_dict[k], b.state_dict[k])
            assert torch.equal(at_pre.state_dict[k], a.state_dict[k])
            assert torch.allclose(half.state_dict[k], (a.state_dict[k] + b.state_dict[k]) / 2, atol=1e-7)
    assert normalised_weights(None, 4) == [0.25] * 4


def test_checkpoints_that_cannot_be_merged_get_one_line(pair, tmp_path):
    pre, ft = pair
    with pytest.raises(ConfigError, match="3 weights for 2 checkpoints"):
        merge_checkpoints([pre, ft], tmp_path / "x.ckpt", [1, 2, 3])
    with pytest.raises(ConfigError, match="each must be finite and >= 0"):
        merge_checkpoints([pre, ft], tmp_path / "x.ckpt", [-1, 2])
    with pytest.raises(ConfigError, match="at least 2 checkpoints"):
        merge_checkpoints([ft], tmp_path / "x.ckpt")
    with pytest.raises(ConfigError, match="one of the checkpoints being merged"):
        merge_checkpoints([pre, ft], ft)
    raw = torch.load(pre, map_location="cpu", weights_only=False)
    k = next(k for k in raw["state_dict"] if k.startswith("backbone.denoiser.") and raw["state_dict"][k].ndim == 2)
    bad = dict(raw, state_dict={**raw["state_dict"], k: torch.zeros(3, 3)})
    torch.save(bad, tmp_path / "shape.ckpt")
    with pytest.raises(ConfigError, match=rf"shape\.ckpt: backbone tensor '{k}' is \(3, 3\)"):
        merge_checkpoints([tmp_path / "shape.ckpt", ft], tmp_path / "x.ckpt")
    norm = dict(raw, mofusion={**raw["mofusion"], "normalizer": {"mean": raw["mofusion"]["normalizer"]["mean"] + 1,
                                                                 "std": raw["mofusion"]["normalizer"]["std"]}})
    torch.save(norm, tmp_path / "norm.ckpt")
    with pytest.raises(ConfigError, match=r"norm\.ckpt: its normalizer differs"):
        merge_checkpoints([tmp_path / "norm.ckpt", ft], tmp_path / "x.ckpt")
    assert not (tmp_path / "x.ckpt").exists()


def test_merge_command(pair, tmp_path, capsys):
    pre, ft = pair
    out = tmp_path / "m.ckpt"
    assert main(["merge", str(pre), str(ft), "--weights", "0.5,0.5", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert f"wrote {out}: a finetune_text2motion checkpoint" in said and "tensors averaged" in said
    assert read_checkpoint(out).meta["merged"]["base"] == str(ft.resolve())
    gen = tmp_path / "gen"  # the merged checkpoint generates like any text-to-motion one
    assert main(["generate", "--ckpt", str(out), "--text", "a person walks", "--seconds", "1", "--steps", "2",
                 "--out", str(gen), "--no-progress"]) == 0
    assert len(list(gen.glob("*.bvh"))) == 1
    assert main(["merge", str(pre), str(ft), "--weights", "a,b", "--out", str(out)]) == 2
    assert "--weights a,b: comma-separated numbers" in capsys.readouterr().err


def test_a_merged_prior_initialises_a_fine_tuning(pair, tmp_path):
    pre, ft = pair
    other = tmp_path / "copy.ckpt"
    other.write_bytes(pre.read_bytes())
    merged = tmp_path / "soup.ckpt"
    merge_checkpoints([other, pre], merged)  # a pretraining base: a prior for the next stage
    assert read_checkpoint(merged, expect="pretrain").meta["merged"]["sources"][1]["path"] == str(pre.resolve())
    ck = read_checkpoint(_finetune(merged, tmp_path, "from_soup", 1), expect="finetune_text2motion")
    assert ck.meta["parent"] == {"path": str(merged.resolve()), "sha256": file_sha256(merged)}


def test_a_soup_of_seeds_then_its_wise_merge_is_one_three_way_merge(pair, tmp_path):
    """Model soups (Wortsman et al. 2022): fine-tunings of one prior with other seeds averaged, then merged with
    the prior, equal the single merge with the product weights, so either route gives the same model."""
    pre, ft = pair
    ft1 = _finetune(pre, tmp_path, "ft_s1", 2, "run.seed=1", "data.seed=1")
    a, b, c = (read_checkpoint(p).state_dict for p in (pre, ft1, ft))
    k = next(k for k in c if k.startswith("backbone.denoiser.") and not torch.equal(b[k], c[k]))  # seeds differ
    soup = tmp_path / "soup.ckpt"
    merge_checkpoints([ft1, ft], soup)
    merge_checkpoints([pre, soup], tmp_path / "wise.ckpt", [0.5, 0.5])
    merge_checkpoints([pre, ft1, ft], tmp_path / "three.ckpt", [0.5, 0.25, 0.25])
    s = read_checkpoint(soup, expect="finetune_text2motion")
    assert [src["path"] for src in s.meta["merged"]["sources"]] == [str(ft1.resolve()), str(ft.resolve())]
    two = read_checkpoint(tmp_path / "wise.ckpt").state_dict
    three = read_checkpoint(tmp_path / "three.ckpt").state_dict
    for key, v in c.items():
        if key in a and torch.is_floating_point(v):
            # the soup is stored in fp32 once before the second merge: equal to its rounding
            assert torch.allclose(two[key], three[key], rtol=1e-6, atol=1e-7), key
            want = (0.5 * a[key].double() + 0.25 * b[key].double() + 0.25 * v.double()).to(v.dtype)
            assert torch.equal(three[key], want), key
    assert not torch.equal(three[k], c[k]) and not torch.equal(three[k], b[k])

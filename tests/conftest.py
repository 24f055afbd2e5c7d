"""Shared fixtures. Real data lives read-only in ../shared/data beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MOFUSION_SHARED_DATA", REPO.parent / "shared" / "data"))
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data: skip when absent, but fail under CI=true."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        msg = f"shared data not found at {p} (see README: ../shared/data)"
        if IN_CI:
            pytest.fail(msg + "; CI=true requires it")
        pytest.skip(msg)
    return p


def bandai_files() -> list[Path]:
    root = shared_path("bandai-namco")
    return sorted(root.glob("dataset-*/data/*.bvh"))


def cmu_files() -> list[Path]:
    root = shared_path("cmu-xia")
    return sorted(root.rglob("*.bvh"))


LAFAN1_JOINTS = [
    ("Hips", -1, (0, 0, 0)), ("LeftUpLeg", 0, (0.1, -0.05, 0)), ("LeftLeg", 1, (0, -0.42, 0)),
    ("LeftFoot", 2, (0, -0.42, 0)), ("LeftToe", 3, (0, -0.05, 0.14)), ("RightUpLeg", 0, (-0.1, -0.05, 0)),
    ("RightLeg", 5, (0, -0.42, 0)), ("RightFoot", 6, (0, -0.42, 0)), ("RightToe", 7, (0, -0.05, 0.14)),
    ("Spine", 0, (0, 0.1, 0)), ("Spine1", 9, (0, 0.12, 0)), ("Spine2", 10, (0, 0.12, 0)), ("Neck", 11, (0, 0.2, 0)),
    ("Head", 12, (0, 0.1, 0)), ("LeftShoulder", 11, (0.05, 0.15, 0)), ("LeftArm", 14, (0.12, 0, 0)),
    ("LeftForeArm", 15, (0.28, 0, 0)), ("LeftHand", 16, (0.25, 0, 0)), ("RightShoulder", 11, (-0.05, 0.15, 0)),
    ("RightArm", 18, (-0.12, 0, 0)), ("RightForeArm", 19, (-0.28, 0, 0)), ("RightHand", 20, (-0.25, 0, 0)),
]  # fmt: skip


@pytest.fixture
def lafan1_skeleton():
    import numpy as np

    from mofusion.skeleton import Skeleton

    return Skeleton(
        joint_names=[n for n, _, _ in LAFAN1_JOINTS],
        parents=[p for _, p, _ in LAFAN1_JOINTS],
        offsets=np.array([o for _, _, o in LAFAN1_JOINTS], dtype=float) * 100,
        unit=0.01,
        name="lafan1-fixture",
    )


def write_lafan1_like(path, frames: int = 90, seed: int = 0, fps: float = 30.0, name: str = "lafan1-fixture") -> Path:
    """Write a BVH with LaFAN1's joint names (cm, 30 fps) and smooth random motion; return its path."""
    import numpy as np
    import torch

    from mofusion.geometry import euler_to_matrix
    from mofusion.skeleton import Motion, Skeleton
    from mofusion.formats.bvh_motion import save_bvh

    skel = Skeleton(
        joint_names=[n for n, _, _ in LAFAN1_JOINTS], parents=[p for _, p, _ in LAFAN1_JOINTS],
        offsets=np.array([o for _, _, o in LAFAN1_JOINTS], dtype=float) * 100, unit=0.01, name=name)
    rng = np.random.default_rng(seed)
    J = skel.num_joints
    t = np.arange(frames)[:, None] / fps
    amp, freq, ph = rng.uniform(5, 25, (1, J, 3)), rng.uniform(0.3, 1.5, (1, J, 3)), rng.uniform(0, 6, (1, J, 3))
    euler = amp * np.sin(2 * np.pi * freq * t[..., None] + ph)
    R = euler_to_matrix(torch.as_tensor(euler), "ZYX")
    trans = skel.translations(frames)
    trans[:, 0] = torch.as_tensor(np.stack([100 * t[:, 0], 90 + 2 * np.sin(6 * t[:, 0]), 20 * t[:, 0]], 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_bvh(path, Motion(skel, R, trans, fps=fps, name=path.stem))
    return path


@pytest.fixture(scope="session")
def bandai_cache_root(tmp_path_factory) -> Path:
    """A folder whose ``cache/`` holds prepared corpora for the whole session: the tests that prepare
    Bandai-Namco at 12.5 fps share one preparation (about 20 s on 2 cores), whichever runs first."""
    return tmp_path_factory.mktemp("bandai-shared")


@pytest.fixture(scope="session")
def tiny_text_ckpt(tmp_path_factory) -> Path:
    """A tiny text-conditioned pretraining checkpoint (3 steps on the built-in corpus), shared by the tests
    of the text benchmarks, alternating control and long sequences."""
    from mofusion.run.config import compose
    from mofusion.run.pretrain import run_pretrain
    from tests.stages.test_pretrain import TINY

    tmp = tmp_path_factory.mktemp("textckpt")
    run = run_pretrain(compose([*TINY, f"data.cache_dir={tmp / 'cache'}", f"run.out_dir={tmp / 'runs'}",
                                "trainer.precision=32-true", "run.plot=false", "text.enabled=true",
                                "trainer.max_steps=3", "trainer.val_check_interval=3", "logger=none",
                                "run.num_samples=0", "run.name=pre"]))
    return run / "checkpoints" / "last.ckpt"


@pytest.fixture(scope="session")
def tiny_music_ckpt(tmp_path_factory) -> Path:
    """A tiny text- and music-conditioned pretraining checkpoint (3 steps on the built-in corpus), shared by
    the tests of music-to-dance fine-tuning and the music benchmark."""
    from mofusion.run.config import compose
    from mofusion.run.pretrain import run_pretrain
    from tests.stages.test_pretrain import TINY

    tmp = tmp_path_factory.mktemp("musicckpt")
    run = run_pretrain(compose([*TINY, f"data.cache_dir={tmp / 'cache'}", f"run.out_dir={tmp / 'runs'}",
                                "trainer.precision=32-true", "run.plot=false", "text.enabled=true",
                                "music.enabled=true", "trainer.max_steps=3", "trainer.val_check_interval=3",
                                "logger=none", "run.num_samples=0", "run.name=pre"]))
    return run / "checkpoints" / "last.ckpt"

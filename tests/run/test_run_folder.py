"""The run folder's life: a failed start leaves nothing, Ctrl-C says how to resume."""

from __future__ import annotations

import pytest
import torch

from mofusion.run.config import compose
from mofusion.run.trainer import run_folder


def test_interrupt_prints_how_to_resume(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("sys.argv", ["mofusion", "pretrain", "trainer.max_steps=50"])
    cfg = compose([f"run.out_dir={tmp_path}", "run.name=r", "logger=none"])
    with pytest.raises(KeyboardInterrupt):
        with run_folder(cfg) as d:
            (d / "checkpoints").mkdir()
            torch.save({"global_step": 7}, d / "checkpoints" / "last.ckpt")
            raise KeyboardInterrupt
    err = capsys.readouterr().err
    assert "holds step 7" in err and "mofusion pretrain trainer.max_steps=50 run.name=r run.resume=last" in err
    # and the run continues: the resume is announced with its step
    with run_folder(compose([f"run.out_dir={tmp_path}", "run.name=r", "run.resume=last", "logger=none"])):
        pass
    assert "from step 7" in capsys.readouterr().out


def test_failed_start_removes_only_its_own_empty_folder(tmp_path):
    cfg = compose([f"run.out_dir={tmp_path}", "run.name=f", "logger=none"])
    with pytest.raises(RuntimeError):
        with run_folder(cfg) as d:
            assert (d / "config.yaml").exists()
            raise RuntimeError("data prepare failed")
    assert not (tmp_path / "f").exists()
    with pytest.raises(RuntimeError):  # something was written: the folder stays
        with run_folder(cfg) as d:
            (d / "csv").mkdir()
            (d / "csv" / "metrics.csv").write_text("step\n0\n")
            raise RuntimeError("crash after logging")
    assert (tmp_path / "f" / "csv" / "metrics.csv").exists()

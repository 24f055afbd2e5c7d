import json
from pathlib import Path

from mofusion.utils.io import table_json_paths, write_table_and_json


def test_a_table_and_its_json_never_share_a_path(tmp_path):
    assert table_json_paths(tmp_path / "r.md") == (tmp_path / "r.md", tmp_path / "r.json")
    assert table_json_paths(tmp_path / "r.json") == (tmp_path / "r.md", tmp_path / "r.json")
    assert table_json_paths(tmp_path / "r.JSON") == (tmp_path / "r.md", tmp_path / "r.JSON")
    assert table_json_paths("out/r") == (Path("out/r"), Path("out/r.json"))
    for out in (tmp_path / "a" / "t.md", tmp_path / "b" / "t.json"):
        table = write_table_and_json(out, "| x |", {"x": 1.5})
        assert table == out.with_suffix(".md") and table.read_text() == "| x |\n"
        assert json.loads(out.with_suffix(".json").read_text()) == {"x": 1.5}

import numpy as np
import pytest

from iaco_onboard.maps import (MapFormatError, load_literature, load_map, load_movingai, load_movingai_scen,
                               load_ros_yaml)


def test_literature_round_trip(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("# start (row,col)=(0, 0) goal (row,col)=(2, 3)\n0 0 1 0\n0 1 0 0\n0 0 0 0\n")
    lit = load_literature(p)
    assert lit.start == (0, 0) and lit.goal == (2, 3)
    assert lit.grid.occupied.tolist() == [[0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 0]]
    assert lit.grid.name == "m"


def test_literature_bad_token_names_file_and_line(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("# hdr\n0 0 0\n0 2 0\n")
    with pytest.raises(MapFormatError) as e:
        load_literature(p)
    assert e.value.line == 3 and str(p) in str(e.value) and ":3:" in str(e.value)


def test_literature_ragged(tmp_path):
    p = tmp_path / "rag.txt"
    p.write_text("0 0 0\n0 0\n")
    with pytest.raises(MapFormatError, match=r"rag.txt:2"):
        load_literature(p)


def test_movingai_round_trip(tmp_path):
    p = tmp_path / "t.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.@T\nG.S\n")
    g = load_movingai(p)
    assert g.occupied.tolist() == [[False, True, True], [False, False, False]]
    s = tmp_path / "t.map.scen"
    s.write_text("version 1\n0\tt.map\t3\t2\t0\t0\t2\t1\t2.41421356\n")
    q = load_movingai_scen(s)[0]
    assert q.start == (0, 0) and q.goal == (1, 2) and abs(q.optimal_length - 2.41421356) < 1e-9


def test_movingai_bad_char_line(tmp_path):
    p = tmp_path / "t.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n")
    with pytest.raises(MapFormatError) as e:
        load_movingai(p)
    assert e.value.line == 6 and "t.map" in str(e.value)


def _write_ros(tmp_path, negate=0, extra=""):
    img = np.array([[254, 0, 205], [254, 254, 0]], dtype=np.uint8)
    (tmp_path / "m.pgm").write_bytes(b"P5\n3 2\n255\n" + img.tobytes())
    y = tmp_path / "m.yaml"
    y.write_text(f"image: m.pgm\nresolution: 0.05\norigin: [1.0, -2.0, 0.0]\nnegate: {negate}\n"
                 f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}")
    return y


def test_ros_round_trip(tmp_path):
    g = load_ros_yaml(_write_ros(tmp_path))
    # 254 -> p = 0.004 free; 0 -> p = 1 occupied; 205 -> p = 0.196 unknown -> occupied
    assert g.occupied.tolist() == [[False, True, True], [False, False, True]]
    assert g.resolution_m == 0.05 and g.origin_xy_m == (1.0, -2.0)
    assert load_map(tmp_path / "m.yaml").shape == (2, 3)


def test_ros_unknown_key_and_bad_yaml(tmp_path):
    with pytest.raises(MapFormatError, match="unknown key"):
        load_ros_yaml(_write_ros(tmp_path, extra="bogus: 1\n"))
    bad = tmp_path / "b.yaml"
    bad.write_text("image: m.pgm\nresolution: [\n")
    with pytest.raises(MapFormatError) as e:
        load_ros_yaml(bad)
    assert "b.yaml" in str(e.value)


def test_shared_literature_maps_load(maps_dir):
    files = sorted((maps_dir / "literature").glob("*.txt"))
    assert len(files) > 50
    for f in files:
        lit = load_literature(f)
        assert lit.start is not None and lit.grid.in_bounds(lit.start) and lit.grid.in_bounds(lit.goal), f

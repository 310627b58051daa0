"""Map sets: npz / PNG folder / ROS map_server / generated sources, validation and errors."""
from __future__ import annotations

import time
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from hmasar_ti import MapError, MapSet, generate_maps, load_maps, save_maps, save_ros_map
from hmasar_ti.maps import label_regions

ROOT = Path(__file__).resolve().parents[1]
DUNGEON = ROOT / ".." / "shared" / "maps" / "dungeon_train.npz"
FREE_RGB = (195, 195, 194)
WALL_RGB = (127, 127, 127)
YELLOW_RGB = (255, 215, 0)


def need_dungeon() -> Path:
    if not DUNGEON.is_file():
        pytest.skip(f"{DUNGEON} is absent")
    return DUNGEON


def grid(text: str) -> np.ndarray:
    rows = [r.strip() for r in text.strip().splitlines()]
    return np.array([[ch == "#" for ch in r] for r in rows], dtype=np.uint8)


def padded(g: np.ndarray, size: int = 60) -> np.ndarray:
    out = np.ones((size, size), dtype=np.uint8)
    out[:g.shape[0], :g.shape[1]] = g
    return out


def write_npz(path: Path, grids: np.ndarray, start=None, names=None, **override) -> Path:
    """An npz in the maps/README.md format; `override` replaces (or, with None, drops) keys,
    `start_raw` replaces the start key as given."""
    start_raw = override.pop("start_raw", None)
    grids = np.asarray(grids, dtype=np.uint8)
    data = {"walls": np.packbits(grids, axis=-1), "shape": np.asarray(grids.shape, dtype=np.int64)}
    if start is not None:
        data["start"] = np.asarray(start, dtype=np.int16)
    if names is not None:
        data["name"] = np.asarray(names)
    data.update(override)
    if start_raw is not None:
        data["start"] = start_raw
    data = {k: v for k, v in data.items() if v is not None}
    np.savez_compressed(path, **data)
    return path


def bfs_regions(free: np.ndarray) -> int:
    """Reference: number of 4-connected regions of one (H, W) bool grid."""
    H, W = free.shape
    seen = np.zeros_like(free, dtype=bool)
    n = 0
    for r in range(H):
        for c in range(W):
            if free[r, c] and not seen[r, c]:
                n += 1
                seen[r, c] = True
                q = deque([(r, c)])
                while q:
                    a, b = q.popleft()
                    for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        x, y = a + da, b + db
                        if 0 <= x < H and 0 <= y < W and free[x, y] and not seen[x, y]:
                            seen[x, y] = True
                            q.append((x, y))
    return n


TWO_ROOMS = grid("""
    ##########
    #....#####
    #....#####
    #....#..##
    ######..##
    ##########
""")      # a 3x4 room (12 cells) and a 2x2 room (4 cells): two regions


# ------------------------------------------------------------------- npz
def test_npz_round_trip(tmp_path):
    ms = generate_maps(7, seed=3)
    path = tmp_path / "set.npz"
    save_maps(path, ms)
    with np.load(path) as d:
        assert d["walls"].dtype == np.uint8 and d["walls"].shape == (7, 60, 8)
        assert d["shape"].tolist() == [7, 60, 60]
        assert d["start"].dtype == np.int16
    back = load_maps(path)
    assert back.walls.dtype == np.uint8 and back.walls.flags.c_contiguous
    np.testing.assert_array_equal(back.walls, ms.walls)
    np.testing.assert_array_equal(back.start, ms.start)
    assert back.names == ms.names
    assert back.source == str(path)
    assert len(back) == 7
    np.testing.assert_array_equal(back.free_counts(), (ms.walls == 0).sum((1, 2)))
    assert back.free_counts().dtype == np.int32
    assert not list(tmp_path.glob("*.tmp")), "temporary file left behind"


def test_npz_round_trip_without_start_and_overwrite(tmp_path):
    g = padded(grid("""
        #####
        #..##
        ##..#
        #####"""))
    ms = MapSet(walls=g[None], start=None, names=["a"], source="x")
    path = tmp_path / "one.npz"
    path.write_bytes(b"old content")
    save_maps(path, ms)
    back = load_maps(path)
    assert back.start is None
    np.testing.assert_array_equal(back.walls[0], g)
    assert back.names == ["a"]


def test_npz_smaller_maps_are_padded(tmp_path):
    g = grid("""
        ######
        #....#
        #.##.#
        #....#
        ######""")
    path = write_npz(tmp_path / "small.npz", g[None], start=[[1, 1]])
    ms = load_maps(path, map_size=12)
    assert ms.walls.shape == (1, 12, 12)
    np.testing.assert_array_equal(ms.walls[0], padded(g, 12))
    assert ms.names == ["small.npz:0"]
    with pytest.raises(MapError, match=r"small\.npz.*5x6 cells, larger than map_size 4x4"):
        load_maps(path, map_size=4)


def test_dungeon_file_loads_fast():
    path = need_dungeon()
    t = time.perf_counter()
    ms = load_maps(path)
    elapsed = time.perf_counter() - t
    assert ms.walls.shape == (5663, 60, 60) and ms.walls.dtype == np.uint8
    assert ms.start.shape == (5663, 2) and ms.start.dtype == np.int16
    assert len(ms.names) == 5663 and ms.names[0].endswith(".png")
    fc = ms.free_counts()
    assert fc.min() >= 200 and fc.max() <= 1000
    assert (ms.walls[:, 45:, :] == 1).all()
    assert elapsed < 3.0, f"loading with validation took {elapsed:.2f} s"


def test_dungeon_border_is_wall_in_the_pictures():
    """The outer border (and a second ring) is already wall in every DungeonMaps picture."""
    with np.load(need_dungeon()) as d:
        w = np.unpackbits(d["walls"], axis=-1)[..., :60]
    assert (w[:, [0, 1, 44], :].all()) and (w[:, :, [0, 1, 58, 59]].all())
    assert (w[:, 45:, :] == 1).all()


def test_npz_slice(tmp_path):
    path = need_dungeon()
    full = load_maps(path)
    part = load_maps(f"{path}:5413:5663")
    assert len(part) == 250 and part.source == f"{path}:5413:5663"
    np.testing.assert_array_equal(part.walls, full.walls[5413:5663])
    np.testing.assert_array_equal(part.start, full.start[5413:5663])
    assert part.names == full.names[5413:5663]
    assert len(load_maps(f"{path}::10")) == 10
    tail = load_maps(f"{path}:-3:")
    assert tail.names == full.names[-3:]
    assert len(full.subset(slice(5, 8))) == 3 and full[4].names == [full.names[4]]


def test_npz_slice_on_small_file(tmp_path):
    ms = generate_maps(6, seed=1)
    path = tmp_path / "six.npz"
    save_maps(path, ms)
    part = load_maps(f"{path}:2:5")
    np.testing.assert_array_equal(part.walls, ms.walls[2:5])
    assert part.names == ms.names[2:5]
    assert load_maps(f"{path}:4:").names == ms.names[4:]
    with pytest.raises(MapError, match=r"six\.npz.*slice 3:3 selects no map of its 6"):
        load_maps(f"{path}:3:3")
    with pytest.raises(MapError, match=r"six\.npz.*slice 2:99 is out of range for its 6 maps"):
        load_maps(f"{path}:2:99")
    with pytest.raises(MapError, match=r"six\.npz.*slice -9: is out of range"):
        load_maps(f"{path}:-9:")
    with pytest.raises(MapError, match=r"nothere\.npz.*does not exist"):
        load_maps(f"{tmp_path / 'nothere.npz'}:1:2")


# ------------------------------------------------------------ PNG folder
def synth_png(walls60: np.ndarray, start) -> np.ndarray:
    """A DungeonMaps-like picture of a grid: every pixel shows the cell it lies in
    (cells are 640/60 x 480/45 px blocks), plus a 16x16 yellow start block on the
    16-px lattice block holding the start cell's sample pixel."""
    y = np.arange(480)
    x = np.arange(640)
    cells = walls60[:45, :60][np.ix_((y * 45) // 480, (x * 60) // 640)]
    img = np.where(cells[..., None] == 1, np.uint8(WALL_RGB), np.uint8(FREE_RGB)).astype(np.uint8)
    if start is not None:
        r, c = int(start[0]), int(start[1])
        sy = ((2 * r + 1) * 480) // 90
        sx = ((2 * c + 1) * 640) // 120
        by, bx = (sy // 16) * 16, (sx // 16) * 16
        img[by:by + 16, bx:bx + 16] = YELLOW_RGB
    return img


def test_png_folder_reproduces_dungeon_npz(tmp_path):
    path = need_dungeon()
    picks = [0, 1, 2, 1000, 4321]
    part = load_maps(path).subset(picks)
    folder = tmp_path / "pngs"
    folder.mkdir()
    for k, i in enumerate(picks):
        Image.fromarray(synth_png(part.walls[k], part.start[k])).save(folder / f"m{k}.png")
    ms = load_maps(folder)
    assert ms.names == [f"m{k}.png" for k in range(len(picks))]
    np.testing.assert_array_equal(ms.walls, part.walls)
    np.testing.assert_array_equal(ms.start, part.start)


def test_png_start_rule_matches_every_dungeon_start():
    """The yellow block covers 1 or 2 cells per axis; rounding their mean half to even
    gives the npz start for all maps (checked on the sample positions alone)."""
    with np.load(need_dungeon()) as d:
        start = d["start"].astype(int)
    for axis, (n, px) in enumerate(((45, 480), (60, 640))):
        sample = ((2 * np.arange(n) + 1) * px) // (2 * n)
        block = sample // 16
        got = []
        for s in start[:, axis]:
            covered = np.flatnonzero(block == block[s])
            got.append(int(np.rint(covered.mean())))
        np.testing.assert_array_equal(got, start[:, axis])


def test_png_conversion_synthetic(tmp_path):
    g = padded(grid("""
        ##########
        ##........
        ##........
        ##...#####
        ##...#####"""))
    img = synth_png(g, (3, 3))               # block covers cells 3 (rows) and 3 (cols) alone
    img[:, :20] = FREE_RGB                   # free pixels on the picture's left edge (cols 0, 1) ...
    img[470:, :] = FREE_RGB                  # ... and bottom edge (row 44): grid border cells stay wall
    folder = tmp_path / "one"
    folder.mkdir()
    Image.fromarray(img).save(folder / "a.png")
    img2 = synth_png(g, (1, 4))              # row 1 / col 4: block covers rows 1-2, cols 4-5
    Image.fromarray(np.concatenate([img2, np.full((480, 640, 1), 255, np.uint8)], -1), "RGBA").save(folder / "b.png")
    ms = load_maps(folder)
    assert ms.names == ["a.png", "b.png"]
    exp = g.copy()
    exp[1:45, 1] = 0                          # column 1 (x = 16) is free; column 0 is the border
    exp[44, 1:59] = 0                         # row 44 (y = 474) is free; it is not the grid border
    np.testing.assert_array_equal(ms.walls[0], exp)
    np.testing.assert_array_equal(ms.walls[1], g)
    assert (ms.walls[:, 45:, :] == 1).all()
    assert ms.start.tolist() == [[3, 3], [2, 4]]   # 2 cells per axis: the even index


def test_png_folder_without_start(tmp_path):
    g = generate_maps(1, seed=5).walls[0]
    folder = tmp_path / "nostart"
    folder.mkdir()
    Image.fromarray(synth_png(g, None)).save(folder / "x.png")
    ms = load_maps(folder)
    assert ms.start is None
    np.testing.assert_array_equal(ms.walls[0], g)


def test_png_folder_errors(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(MapError, match=r"empty.*holds no \.png file"):
        load_maps(empty)
    bad = tmp_path / "badsize"
    bad.mkdir()
    Image.fromarray(np.zeros((100, 200, 3), np.uint8)).save(bad / "s.png")
    with pytest.raises(MapError, match=r"s\.png.*200x100 px; expected a 640x480"):
        load_maps(bad)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "z.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(MapError, match=r"z\.png.*cannot be read"):
        load_maps(broken)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    g = generate_maps(1, seed=2)
    Image.fromarray(synth_png(g.walls[0], g.start[0])).save(mixed / "a.png")
    Image.fromarray(synth_png(g.walls[0], None)).save(mixed / "b.png")
    with pytest.raises(MapError, match=r"b\.png.*\(map 1\).*no yellow start marker"):
        load_maps(mixed)


# ------------------------------------------------------------------- ROS
def test_ros_round_trip(tmp_path):
    g = generate_maps(1, seed=11).walls[0]
    y = save_ros_map(tmp_path / "m.yaml", g, resolution=0.05)
    assert Path(y) == tmp_path / "m.yaml"
    assert (tmp_path / "m.pgm").read_bytes().startswith(b"P5")
    meta = (tmp_path / "m.yaml").read_text()
    for line in ("image: m.pgm", "mode: trinary", "negate: 0", "occupied_thresh: 0.65",
                 "free_thresh: 0.196", "origin: [0.0, 0.0, 0.0]", "resolution: 0.05"):
        assert line in meta
    pix = np.asarray(Image.open(tmp_path / "m.pgm"))
    assert set(np.unique(pix).tolist()) == {0, 254}
    np.testing.assert_array_equal(pix == 0, g == 1)       # image row 0 = grid row 0 (top)
    ms = load_maps(tmp_path / "m.yaml")
    assert ms.start is None and ms.names == ["m.yaml"]
    np.testing.assert_array_equal(ms.walls[0], g)


def test_ros_round_trip_small_asymmetric_and_known(tmp_path):
    g = grid("""
        #######
        #...###
        #.#...#
        #######""")
    save_ros_map(tmp_path / "s.yaml", g, 0.1)
    np.testing.assert_array_equal(load_maps(tmp_path / "s.yaml", map_size=9).walls[0], padded(g, 9))
    known = np.where(g == 1, 1, 0).astype(np.int8)
    known[2, 3:6] = -1                       # unknown free cells become walls
    save_ros_map(tmp_path / "k.yaml", g, 0.1, known=known)
    pix = np.asarray(Image.open(tmp_path / "k.pgm"))
    assert pix[2, 3] == 205 and pix[1, 1] == 254 and pix[0, 0] == 0
    exp = g.copy()
    exp[2, 3:6] = 1
    np.testing.assert_array_equal(load_maps(tmp_path / "k.yaml", map_size=7).walls[0], padded(exp, 7))
    with pytest.raises(MapError, match=r"k\.yaml.*4x7 cells, larger than map_size 5x5"):
        load_maps(tmp_path / "k.yaml", map_size=5)


def write_ros(tmp_path: Path, name: str, pixels, negate=0, free=0.196, occ=0.65, mode=None) -> Path:
    pixels = np.asarray(pixels, dtype=np.uint8)
    h, w = pixels.shape
    (tmp_path / f"{name}.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())
    text = (f"image: {name}.pgm\nresolution: 0.5\norigin: [-1.0, 2.0, 0.0]\n"
            f"negate: {negate}\noccupied_thresh: {occ}\nfree_thresh: {free}\n")
    if mode:
        text += f"mode: {mode}\n"
    (tmp_path / f"{name}.yaml").write_text(text)
    return tmp_path / f"{name}.yaml"


def test_ros_thresholds_and_negate(tmp_path):
    # p = (255 - v) / 255: 254 -> .004, 230 -> .098, 200 -> .216, 150 -> .41, 100 -> .61, 0 -> 1
    row = [254, 230, 200, 150, 100, 0]
    pix = np.array([row, [0] * 6])
    ms = load_maps(write_ros(tmp_path, "a", pix), map_size=6)
    assert ms.walls[0, 0].tolist() == [0, 0, 1, 1, 1, 1]
    assert ms.walls[0, 1:].all()
    ms = load_maps(write_ros(tmp_path, "b", pix, free=0.5, occ=0.9), map_size=6)
    assert ms.walls[0, 0].tolist() == [0, 0, 0, 0, 1, 1]
    # negate 1: p = v / 255, only 0 is below 0.196 -> free; second row (all 0) free too
    ms = load_maps(write_ros(tmp_path, "c", pix, negate=1), map_size=6)
    assert ms.walls[0, 0].tolist() == [1, 1, 1, 1, 1, 0]
    assert not ms.walls[0, 1].any()
    # scale mode treats partial occupancy as wall, like unknown
    ms = load_maps(write_ros(tmp_path, "d", pix, mode="scale"), map_size=6)
    assert ms.walls[0, 0].tolist() == [0, 0, 1, 1, 1, 1]
    # image row 0 is grid row 0
    top = np.array([[254, 254], [0, 0]])
    assert load_maps(write_ros(tmp_path, "e", top), map_size=2).walls[0].tolist() == [[0, 0], [1, 1]]


def test_ros_errors(tmp_path):
    y = write_ros(tmp_path, "ok", [[254, 254]])
    text = y.read_text()
    (tmp_path / "nokey.yaml").write_text(text.replace("free_thresh: 0.196\n", ""))
    with pytest.raises(MapError, match=r"nokey\.yaml.*lacks key\(s\) free_thresh"):
        load_maps(tmp_path / "nokey.yaml")
    (tmp_path / "noimg.yaml").write_text(text.replace("image: ok.pgm", "image: gone.pgm"))
    with pytest.raises(MapError, match=r"noimg\.yaml.*gone\.pgm.*does not exist"):
        load_maps(tmp_path / "noimg.yaml")
    (tmp_path / "badth.yaml").write_text(text.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"))
    with pytest.raises(MapError, match=r"badth\.yaml.*occupied_thresh = 1\.5"):
        load_maps(tmp_path / "badth.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(MapError, match=r"list\.yaml.*must hold a mapping"):
        load_maps(tmp_path / "list.yaml")
    two = write_ros(tmp_path, "two", [[254, 0, 254]])
    with pytest.raises(MapError, match=r"two\.yaml.*2 separate 4-connected free regions"):
        load_maps(two)
    assert load_maps(two, largest_region=True).walls[0, 0, :3].tolist() == [0, 1, 1]


# ------------------------------------------------------------- generator
def test_generator_properties_and_speed():
    t = time.perf_counter()
    ms = generate_maps(512, seed=0)
    elapsed = time.perf_counter() - t
    assert elapsed < 2.0, f"512 maps took {elapsed:.2f} s"
    assert ms.walls.shape == (512, 60, 60) and ms.walls.dtype == np.uint8
    assert ms.start.shape == (512, 2) and ms.start.dtype == np.int16
    top_free = (ms.walls[:, :45, :] == 0).sum((1, 2))
    assert top_free.min() >= 250 and top_free.max() <= 1000
    assert (ms.walls[:, 45:, :] == 1).all()
    assert ms.walls[:, 0, :].all() and ms.walls[:, -1, :].all()
    assert ms.walls[:, :, 0].all() and ms.walls[:, :, -1].all()
    counts, _ = label_regions(ms.walls == 0, labels=False)
    assert (counts == 1).all()
    assert (ms.walls[np.arange(512), ms.start[:, 0], ms.start[:, 1]] == 0).all()
    # the maps differ
    assert len({w.tobytes() for w in ms.walls}) == 512
    # and the generated: source gives the same maps
    src = load_maps("generated:512:0")
    np.testing.assert_array_equal(src.walls, ms.walls)
    np.testing.assert_array_equal(src.start, ms.start)
    assert src.source == "generated:512:0"


def test_generator_deterministic_and_prefix_stable():
    a = generate_maps(20, seed=7)
    b = generate_maps(5, seed=7)
    np.testing.assert_array_equal(a.walls[:5], b.walls)
    np.testing.assert_array_equal(a.start[:5], b.start)
    assert b.names == a.names[:5]
    c = generate_maps(20, seed=7)
    np.testing.assert_array_equal(a.walls, c.walls)
    d = generate_maps(20, seed=8)
    assert not (d.walls == a.walls).all(axis=(1, 2)).any()


def corridor_cells(free: np.ndarray) -> np.ndarray:
    """Cells of a corridor: free cells whose free run across one axis has 2..4 cells
    (walls on both sides) while the free run along the other axis has >= 8 cells."""
    def runs(f):                      # run length of the free run through each cell, along axis 1
        out = np.zeros(f.shape, dtype=np.int32)
        for r in range(f.shape[0]):
            c = 0
            while c < f.shape[1]:
                if f[r, c]:
                    e = c
                    while e < f.shape[1] and f[r, e]:
                        e += 1
                    out[r, c:e] = e - c
                    c = e
                else:
                    c += 1
        return out
    horiz = runs(free)
    vert = runs(free.T).T
    return free & (((vert >= 2) & (vert <= 4) & (horiz >= 8)) | ((horiz >= 2) & (horiz <= 4) & (vert >= 8)))


def holes(free: np.ndarray) -> int:
    """Number of wall components (8-connected) not joined to the outer wall: loops of the free space."""
    H, W = free.shape
    wall = np.pad(~free, 1, constant_values=True)
    seen = np.zeros_like(wall)
    n = 0
    for r in range(H + 2):
        for c in range(W + 2):
            if wall[r, c] and not seen[r, c]:
                n += 1
                seen[r, c] = True
                q = deque([(r, c)])
                while q:
                    a, b = q.popleft()
                    for da in (-1, 0, 1):
                        for db in (-1, 0, 1):
                            x, y = a + da, b + db
                            if 0 <= x < H + 2 and 0 <= y < W + 2 and wall[x, y] and not seen[x, y]:
                                seen[x, y] = True
                                q.append((x, y))
    return n - 1                                     # the outer wall component is one


def test_generator_style_corridors_and_loops():
    ms = generate_maps(40, seed=123)
    free = ms.walls == 0
    for i in range(len(ms)):
        assert corridor_cells(free[i]).sum() >= 8, f"map {i} has no corridor"
    loops = [holes(free[i]) for i in range(len(ms))]
    assert sum(h > 0 for h in loops) >= 10, loops


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**63 - 1), index=st.integers(0, 40))
def test_generator_property_over_seeds(seed, index):
    ms = generate_maps(index + 1, seed=seed)
    w = ms.walls[index]
    assert 250 <= int((w[:45] == 0).sum()) <= 1000
    assert (w[45:] == 1).all() and w[0].all() and w[:, 0].all() and w[:, -1].all()
    assert bfs_regions(w == 0) == 1
    assert w[ms.start[index, 0], ms.start[index, 1]] == 0
    assert corridor_cells(w == 0).any()
    if index:
        np.testing.assert_array_equal(generate_maps(1, seed=seed).walls[0], ms.walls[0])


def test_generator_map_size():
    ms = generate_maps(3, seed=0, map_size=80)
    assert ms.walls.shape == (3, 80, 80)
    np.testing.assert_array_equal(ms.walls[:, :60, :60], generate_maps(3, seed=0).walls[:, :60, :60])
    assert (ms.walls[:, 60:, :] == 1).all() and (ms.walls[:, :, 60:] == 1).all()
    small = load_maps("generated:4:1", map_size=24)
    assert small.walls.shape == (4, 24, 24)
    assert (label_regions(small.walls == 0, labels=False)[0] == 1).all()


# ------------------------------------------------------ regions / validation
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(1, 12), st.integers(1, 12),
       st.floats(0.2, 0.7))
def test_label_regions_matches_bfs(seed, m, h, w, share):
    rng = np.random.default_rng(seed)
    free = rng.random((m, h, w)) > share
    counts, labels = label_regions(free, chunk=2)
    assert counts.tolist() == [bfs_regions(f) for f in free]
    assert (labels[~free] == -1).all()
    for k in range(m):          # same label <=> same region: the label is the region's first cell
        for lab in np.unique(labels[k][labels[k] >= 0]):
            r, c = divmod(int(lab), w)
            assert labels[k, r, c] == lab


def test_several_regions_error_and_largest_region(tmp_path):
    g = padded(TWO_ROOMS, 10)
    ok = padded(grid("""
        ####
        #..#
        ####"""), 10)
    path = write_npz(tmp_path / "two.npz", np.stack([ok, g]), start=[[1, 1], [3, 6]], names=["ok", "tworooms"])
    with pytest.raises(MapError, match=r"map 1 \('tworooms'\) of map file .*two\.npz.* has 2 separate "
                                       r"4-connected free regions \(sizes 12, 4\); expected one.*"
                                       r"`maps\.largest_region: true`"):
        load_maps(path, map_size=10)
    ms = load_maps(path, map_size=10, largest_region=True)
    exp = g.copy()
    exp[3:5, 6:8] = 1
    np.testing.assert_array_equal(ms.walls[1], exp)
    np.testing.assert_array_equal(ms.walls[0], ok)
    assert ms.start[1].tolist() == [3, 4]         # moved to the nearest cell of the kept room
    assert ms.start[0].tolist() == [1, 1]


def test_validation_errors(tmp_path):
    g = padded(grid("""
        #####
        #...#
        #####"""), 8)
    with pytest.raises(MapError, match=r"map 1 .*of map file .*nofree\.npz.* has no free cell"):
        load_maps(write_npz(tmp_path / "nofree.npz", np.stack([g, np.ones_like(g)])), map_size=8)
    with pytest.raises(MapError, match=r"map 0 .*startwall\.npz.*start cell \(0, 0\) is a wall"):
        load_maps(write_npz(tmp_path / "startwall.npz", g[None], start=[[0, 0]]), map_size=8)
    with pytest.raises(MapError, match=r"map 0 .*startout\.npz.*start cell \(1, 9\) lies outside the 8x8 grid"):
        load_maps(write_npz(tmp_path / "startout.npz", g[None], start=[[1, 9]]), map_size=8)
    with pytest.raises(MapError, match=r"big\.npz.*8x8 cells, larger than map_size 6x6"):
        load_maps(write_npz(tmp_path / "big.npz", g[None]), map_size=6)


def test_npz_format_errors(tmp_path):
    g = padded(grid("""
        #####
        #...#
        #####"""), 8)[None]
    good = write_npz(tmp_path / "good.npz", g, start=[[1, 1]], names=["g"])
    assert len(load_maps(good, map_size=8)) == 1
    cut = tmp_path / "cut.npz"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapError, match=r"cut\.npz.*not a readable npz file"):
        load_maps(cut, map_size=8)
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip file at all")
    with pytest.raises(MapError, match=r"junk\.npz.*not a readable npz file"):
        load_maps(tmp_path / "junk.npz")
    with pytest.raises(MapError, match=r"nowalls\.npz' has no key 'walls'"):
        load_maps(write_npz(tmp_path / "nowalls.npz", g, walls=None), map_size=8)
    with pytest.raises(MapError, match=r"noshape\.npz' has no key 'shape'"):
        load_maps(write_npz(tmp_path / "noshape.npz", g, shape=None), map_size=8)
    with pytest.raises(MapError, match=r"wshape\.npz.*'walls' must be uint8 of shape \(1, 8, 1\).*shape \(1, 8, 2\)"):
        load_maps(write_npz(tmp_path / "wshape.npz", g, walls=np.zeros((1, 8, 2), np.uint8)), map_size=8)
    with pytest.raises(MapError, match=r"wdtype\.npz.*'walls' must be uint8.*got dtype int32"):
        load_maps(write_npz(tmp_path / "wdtype.npz", g, walls=np.packbits(g, axis=-1).astype(np.int32)), map_size=8)
    with pytest.raises(MapError, match=r"sshape\.npz.*'shape' must be 3 integers"):
        load_maps(write_npz(tmp_path / "sshape.npz", g, shape=np.array([1.0, 8.0, 8.0])), map_size=8)
    with pytest.raises(MapError, match=r"start\.npz.*'start' must be integer of shape \(1, 2\).*float64"):
        load_maps(write_npz(tmp_path / "start.npz", g, start_raw=np.array([[1.0, 1.0]])), map_size=8)
    with pytest.raises(MapError, match=r"start2\.npz.*'start' must be integer of shape \(1, 2\).*shape \(2, 2\)"):
        load_maps(write_npz(tmp_path / "start2.npz", g, start=[[1, 1], [1, 2]]), map_size=8)
    with pytest.raises(MapError, match=r"name\.npz.*'name' must be strings of shape \(1,\)"):
        load_maps(write_npz(tmp_path / "name.npz", g, names=[1, 2]), map_size=8)


def test_source_errors(tmp_path):
    with pytest.raises(MapError, match=r"missing\.npz' does not exist; expected a \.npz file"):
        load_maps(tmp_path / "missing.npz")
    with pytest.raises(MapError, match=r"nofolder' does not exist; expected .*PNGs"):
        load_maps(tmp_path / "nofolder")
    (tmp_path / "maps.txt").write_text("hello")
    with pytest.raises(MapError, match=r"maps\.txt' is of an unknown kind \(suffix '\.txt'\); expected"):
        load_maps(tmp_path / "maps.txt")
    with pytest.raises(MapError, match=r"generated:abc:0.*COUNT 'abc' is not an integer"):
        load_maps("generated:abc:0")
    with pytest.raises(MapError, match=r"generated:0:1.*COUNT 0 is below 1; expected .* COUNT >= 1"):
        load_maps("generated:0:1")
    with pytest.raises(MapError, match=r"generated:-3:1.*COUNT -3 is below 1"):
        load_maps("generated:-3:1")
    with pytest.raises(MapError, match=r"generated:2\.5:1.*COUNT '2\.5' is not an integer"):
        load_maps("generated:2.5:1")
    with pytest.raises(MapError, match=r"generated:5'.*expected generated:COUNT:SEED"):
        load_maps("generated:5")
    with pytest.raises(MapError, match=r"generated:5:x.*SEED 'x' is not an integer"):
        load_maps("generated:5:x")
    with pytest.raises(MapError, match=r"generated:5:-1.*SEED -1 is below 0; expected .* SEED >= 0"):
        load_maps("generated:5:-1")
    with pytest.raises(MapError, match=r"count = 0; expected a positive integer"):
        generate_maps(0, seed=1)
    with pytest.raises(MapError, match=r"map_size = 8; the generator needs map_size >= 16"):
        generate_maps(1, seed=1, map_size=8)
    assert issubclass(MapError, ValueError)

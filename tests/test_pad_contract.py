"""The pad layout files (configs/pads/) pinned on both sides: the renderer's loader (sitl_mock.pad_layout) and the
client's (offboard.vision.pad_layout) share no code; here both read the same documents and must agree on what
each says (ids, sizes, offsets, dictionary) and on which they refuse, naming the same key."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from offboard.config import ConfigError as ClientConfigError
from offboard.vision import pad_layout as client
from sitl_mock import pad_layout as mock
from sitl_mock.config import ConfigError as MockConfigError

PADS = Path(__file__).resolve().parents[1] / "configs" / "pads"

GOOD = {
    "name": "t",
    "dictionary": "DICT_4X4_250",
    "markers": [
        {"id": 45, "size_m": 4.0, "center_ne_m": [0.0, 0.0]},
        {"id": 16, "size_m": 0.44, "center_ne_m": [0.0, 0.0]},   # nested in 45's black square
        {"id": 2, "size_m": 0.1, "center_ne_m": [0.36, 0.0]},   # beside 16: quiet zones touch, squares clear
        {"id": 7, "size_m": 1.0, "center_ne_m": [3.5, 0.0]},    # beside 45, outside it
    ],
}


def _both(doc):
    return mock.parse_pad_layout(doc, "t.yaml"), client.parse_pad_layout(doc, "t.yaml")


def _same(m: mock.PadLayout, c: client.PadLayout) -> None:
    assert (m.name, m.dictionary) == (c.name, c.dictionary)
    assert [(x.id, x.size_m, x.center_ne_m) for x in m.markers] == [(x.id, x.size_m, x.center_ne_m) for x in c.markers]


@pytest.mark.parametrize("path", sorted(PADS.glob("*.yaml")), ids=lambda p: p.stem)
def test_that_both_loaders_read_every_bundled_layout_alike(path):
    m, c = mock.load_pad_layout(path.stem), client.load_pad_layout(path.stem)
    _same(m, c)
    assert m.name == path.stem
    m2, c2 = mock.load_pad_layout(str(path)), client.load_pad_layout(str(path))  # by path too
    _same(m2, c2)


def test_that_the_single_4m_layout_is_camera_modes_former_pad():
    m = mock.load_pad_layout("single-4m")
    assert m.dictionary == "DICT_4X4_50" and [(x.id, x.size_m, x.center_ne_m) for x in m.markers] == [
        (0, 4.0, (0.0, 0.0))]
    assert client.load_pad_layout("single-4m").is_single_centred


def test_that_a_good_document_reads_alike_and_ids_can_be_replaced_alike():
    m, c = _both(GOOD)
    _same(m, c)
    ids = (130, 131, 9, 8)
    _same(m.with_ids(ids), c.with_ids(ids))
    # The corners the client matches are cv2.aruco's order: NW, NE, SE, SW of the square.
    assert c.marker(2).corners_ne_m().tolist() == [[0.41, -0.05], [0.41, 0.05], [0.31, 0.05], [0.31, -0.05]]


def _bad(edit):
    doc = copy.deepcopy(GOOD)
    edit(doc)
    return doc


BAD = [
    (lambda d: d.pop("dictionary"), "dictionary: missing key"),
    (lambda d: d.update(colour="red"), "colour: unknown key"),
    (lambda d: d.update(dictionary="DICT_NOPE"), "dictionary: not a cv2.aruco dictionary"),
    (lambda d: d.update(markers=[]), "markers: a layout needs at least one marker"),
    (lambda d: d["markers"][1].update(id=45), "markers.1.id: id 45 is used twice"),
    (lambda d: d["markers"][1].update(id=250), "markers.1.id: must be in 0..249"),
    (lambda d: d["markers"][2].update(size_m=0.0), "markers.2.size_m: must be > 0"),
    (lambda d: d["markers"][2].update(size_m="0.1"), "markers.2.size_m"),
    (lambda d: d["markers"][2].update(center_ne_m=[0.3, 0.0]), "markers.2.center_ne_m: marker 2 overlaps marker 16"),
    (lambda d: d["markers"][3].update(center_ne_m=[2.5, 0.0]), "markers.3.center_ne_m: marker 7 overlaps marker 45"),
    (lambda d: d["markers"][1].update(center_ne_m=[1.9, 0.0]), "markers.1.center_ne_m: marker 16 overlaps marker 45"),
    (lambda d: d["markers"][0].update(size_m=float("nan")), "markers.0.size_m"),
]


@pytest.mark.parametrize(("edit", "message"), BAD, ids=[m for _, m in BAD])
def test_that_both_loaders_refuse_the_same_documents_naming_the_key(edit, message):
    doc = _bad(edit)
    with pytest.raises(MockConfigError, match=message.replace(".", r"\.")) as em:
        mock.parse_pad_layout(doc, "t.yaml")
    with pytest.raises(ClientConfigError, match=message.replace(".", r"\.")) as ec:
        client.parse_pad_layout(doc, "t.yaml")
    assert str(em.value).startswith("t.yaml: ") and str(ec.value).startswith("t.yaml: ")


def test_that_a_missing_layout_file_is_refused_on_both_sides():
    with pytest.raises(MockConfigError, match="no such pad layout"):
        mock.load_pad_layout("no-such-pad")
    with pytest.raises(ClientConfigError, match="no such pad layout"):
        client.load_pad_layout("no-such-pad")


def test_that_the_cross_4m_layout_is_board_4m_with_four_4m_arms_on_both_sides():
    # The regression campaign's pad (configs/pads/cross-4m.yaml): board-4m's markers unchanged (the last metre
    # is flown on them as before), then four 4 m markers north, east, south and west, two cells of white between
    # their black squares and the centre marker's, clear of the reach of the campaign's near-pad spheres but
    # for an arm's inner end (silhouette <= 2 m from the centre plus a diameter <= 2 m: 4 m).
    m, c = mock.load_pad_layout("cross-4m"), client.load_pad_layout("cross-4m")
    _same(m, c)
    board = mock.load_pad_layout("board-4m")
    assert m.dictionary == board.dictionary and m.markers[:len(board.markers)] == board.markers
    arms = m.markers[len(board.markers):]
    pitch = 16.0 / 3.0
    assert [(a.size_m, a.center_ne_m) for a in arms] == [
        (4.0, pytest.approx((pitch, 0.0))), (4.0, pytest.approx((0.0, pitch))),
        (4.0, pytest.approx((-pitch, 0.0))), (4.0, pytest.approx((0.0, -pitch)))]
    cell = 4.0 / 6.0  # DICT_4X4: 4 bits + the black border a side
    assert pitch - 4.0 == pytest.approx(2 * cell)  # white between the black squares: two quiet zones
    assert min(max(abs(a.center_ne_m[0]), abs(a.center_ne_m[1])) - 2.0 for a in arms) == pytest.approx(10 / 3)
    assert client.load_pad_layout("cross-4m").marker(45).center_ne_m == (0.0, 0.0)
    # A second pad of the layout: 11 other ids, the first two white-centred (room for the nested markers).
    ids = (130, 131, 6, 7, 8, 9, 10, 24, 25, 26, 27)
    _same(m.with_ids(ids), c.with_ids(ids))
    assert m.extent_m() == pytest.approx(pitch + 2.0 * 8 / 6)  # 8 m: the arms' quiet zones

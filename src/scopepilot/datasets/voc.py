"""Pascal VOC reader: ``Annotations/*.xml`` with ``<size>`` and ``<object><bndbox>``, ``JPEGImages/``.

[R] Corners are taken as written, as pixel-edge coordinates (px): the box spans
``xmin … xmax``, its width is ``xmax − xmin``. The VOC devkit counts pixels from 1 and
includes ``xmax``, which would move a box by at most 1 px; annotation tools differ on this
(m2cai16-tool-locations holds 0 and negative corners and ``xmax`` beyond the width, so its
boxes are not devkit-1-based), and the clipping of :mod:`~scopepilot.datasets.boxes` makes
either reading land inside the image.

A folder without ``Annotations/`` is read flat: the XML files and the images side by side.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from scopepilot.datasets.image_size import check_size, image_size
from scopepilot.datasets.records import (IMAGE_SUFFIXES, DatasetError, Frame, Source, frame_size, make_box,
                                         parse_number)


def _folders(source: Path) -> tuple[Path, Path]:
    """(annotation folder, image folder) of a VOC source."""
    ann = source / "Annotations" if (source / "Annotations").is_dir() else source
    img = source / "JPEGImages" if (source / "JPEGImages").is_dir() else ann
    return ann, img


def _parse(xml: Path) -> ET.Element:
    """The root ``<annotation>`` of one file; a malformed file is a one-line error naming it."""
    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError as err:
        raise DatasetError(f"{xml}: is not valid XML ({err})") from None
    except OSError as err:
        raise DatasetError(f"{xml}: cannot be read ({err.strerror or err})") from None
    if root.tag != "annotation":
        raise DatasetError(f"{xml}: the top element is <{root.tag}>, not a VOC <annotation>")
    return root


def _text(elem: ET.Element, tag: str, where: str) -> str:
    """The text of the child ``tag`` of ``elem``, or an error naming what is missing."""
    child = elem.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise DatasetError(f"{where}: <{tag}> is missing or empty")
    return child.text.strip()


def _boxes(root: ET.Element, xml: Path) -> tuple:
    """Every ``<object>`` of one annotation as boxes (px)."""
    boxes = []
    for k, obj in enumerate(root.findall("object")):
        where = f"{xml} (object {k + 1})"
        cls = _text(obj, "name", where)
        bnd = obj.find("bndbox")
        if bnd is None:
            raise DatasetError(f"{where}: <bndbox> is missing")
        x0, y0, x1, y1 = (parse_number(_text(bnd, t, where), t, where) for t in ("xmin", "ymin", "xmax", "ymax"))
        boxes.append(make_box(cls, x0, y0, x1, y1, where))
    return tuple(boxes)


def _image(root: ET.Element, xml: Path, img_dir: Path) -> Path:
    """The image of one annotation: its ``<filename>``, else the XML's name with an image suffix."""
    named = root.findtext("filename")
    candidates = [img_dir / Path(named.strip()).name] if named and named.strip() else []
    candidates += [img_dir / f"{xml.stem}{s}" for s in IMAGE_SUFFIXES]
    for path in candidates:
        if path.is_file():
            return path
    raise DatasetError(f"{xml}: its image {candidates[0].name} is not in {img_dir}")


def _size(root: ET.Element, xml: Path, image: Path) -> tuple[int, int]:
    """The frame's size (px): the annotation's ``<size>``, checked against the image; the image's when absent."""
    size = root.find("size")
    if size is None:
        return image_size(image)
    width, height = frame_size(size.findtext("width"), size.findtext("height"), f"{xml} <size>")
    check_size(image, width, height, xml)
    return width, height


def read_frame(xml: Path, img_dir: Path) -> Frame:
    """One VOC annotation file as a :class:`~scopepilot.datasets.records.Frame`."""
    root = _parse(xml)
    image = _image(root, xml, img_dir)
    width, height = _size(root, xml, image)
    return Frame(image=image, width=width, height=height, boxes=_boxes(root, xml), annotation=xml)


def read_voc(source: Path) -> Source:
    """Every annotated frame of a VOC folder, sorted by file name.

    Images without an XML file are skipped and counted (``images_without_annotation_skipped``):
    VOC does not say whether such a frame shows no instrument or was never labelled.
    """
    source = Path(source)
    if not source.is_dir():
        raise DatasetError(f"SOURCE: {source} is not a folder (a VOC source holds Annotations/ and JPEGImages/)")
    ann_dir, img_dir = _folders(source)
    xmls = sorted(ann_dir.glob("*.xml"))
    if not xmls:
        raise DatasetError(f"SOURCE: no *.xml annotation in {ann_dir}")
    frames = [read_frame(x, img_dir) for x in xmls]
    used = {f.image.name for f in frames}
    orphans = sum(1 for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.name not in used)
    return Source(frames, {"images_without_annotation_skipped": orphans} if orphans else {})

#!/usr/bin/env python3
"""Reads castforge's inner_layout.svg and inner_layout.dxf with independent readers (the standard
library's XML parser; ezdxf) and prints {"svg": [...], "dxf": [...], "dxf_version": ..., "svg_viewbox": [...]}:
each closed outline's length in mm, in file order. Used by tests/cli/inner_layer_cli_test.cpp."""
import json
import math
import re
import sys
import xml.etree.ElementTree as ET

import ezdxf


def svg_lengths(path):
    root = ET.parse(path).getroot()
    lengths = []
    for element in root.iter():
        if not element.tag.endswith("path"):
            continue
        d = element.get("d")
        numbers = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", d)]
        if not d.strip().endswith("Z"):
            raise SystemExit("svg: an open path")
        points = list(zip(numbers[0::2], numbers[1::2]))
        lengths.append(sum(math.dist(points[i], points[(i + 1) % len(points)]) for i in range(len(points))))
    return lengths, [float(v) for v in root.get("viewBox").split()]


def dxf_lengths(path):
    doc = ezdxf.readfile(path)
    lengths = []
    for entity in doc.modelspace():
        if entity.dxftype() == "POLYLINE":
            if not entity.is_closed:
                raise SystemExit("dxf: an open POLYLINE")
            points = [(v.dxf.location.x, v.dxf.location.y) for v in entity.vertices]
        elif entity.dxftype() == "LWPOLYLINE":
            if not entity.closed:
                raise SystemExit("dxf: an open LWPOLYLINE")
            points = [(p[0], p[1]) for p in entity.get_points()]
        else:
            continue
        lengths.append(sum(math.dist(points[i], points[(i + 1) % len(points)]) for i in range(len(points))))
    return lengths, doc.dxfversion


svg, viewbox = svg_lengths(sys.argv[1])
dxf, version = dxf_lengths(sys.argv[2])
print(json.dumps({"svg": svg, "dxf": dxf, "dxf_version": version, "svg_viewbox": viewbox}))

#!/usr/bin/env python3
"""The robustness matrix of issue 16: castforge design on every input we have, and whether each cast
closes.

    tests/robustness/matrix.py [--exe build/castforge] [--reduced] [--check] [--out DIR] [--only LABEL_PREFIX,...]
                               [--design-args "--load-directions 4"]

Rows: the samples (forearm, lower-leg, neck, wrist) at input.sample_seed 0, 1 and 2 (0 and 1 with --reduced), the real scans in
../shared/data (lower-leg-ampscan.stl, lower-leg-openlimb-mean-skin.stl; skipped with a message when
the folder is absent) and the forearm sample written in metres (read by --units auto). Each row is
one `castforge design` run with a synthetic capture; the table (markdown, printed) gives the exit
code, whether both halves are closed and manifold (castforge info), the pins on each seam, the strap
slots on each half and whether every (half, seam, end) has one, the uniform baseline's coverage
difference, E_T optimized vs uniform, the peak stress of the assembly (the two halves joined at the
pins, docs/structural.md "The assembly") against sigma_bar, the stiffness of the assembly against
that of the same solid in one piece, and the time. --design-args: more flags for every row's
`castforge design` (e.g. the rig from four directions).

--reduced: about 20k triangles and 200 cells, 2 mm FEA voxels (the CI test; the lower leg at seed 0
keeps 1 mm: the 330 mm leg at 1 mm is an ordinary case). --check: exit 1 unless
every row closes: exit 0, both halves closed and manifold, at least 2 pins per seam, a strap slot at
each end of each seam on each half; and that the FEA analysed the assembly with every pin joined and
found it less stiff than the one-piece solid; and, at full size, that under the optimized cast the sensitive
half of the skin is cooler than under the uniform one (p95 of theta - tau, issue 29; reported only with
--reduced, where 200 cells leave the pattern too little freedom for it).
"""
import argparse, json, os, subprocess, sys, tempfile, time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")


def rows(reduced):
    size = ["--cells", "200", "--fea-voxel", "2"] if reduced else []
    for part in ("forearm", "lower-leg", "neck", "wrist"):
        # The CI run (--reduced) takes two seeds per part to keep the suite's time; the full table all three.
        for seed in ((0, 1) if reduced else (0, 1, 2)):
            if reduced and part == "lower-leg" and seed == 0:
                # the 330 mm lower leg at the default 1 mm FEA voxels (no voxel count limit per axis)
                yield f"{part} seed {seed} (1 mm FEA voxels)", "sample", part, seed, ["--cells", "200"]
            else:
                yield f"{part} seed {seed}", "sample", part, seed, size
    scan_size = ["--cells", "200", "--fea-voxel", "2"] if reduced else []
    for name in ("lower-leg-ampscan.stl", "lower-leg-openlimb-mean-skin.stl"):
        yield name, "scan", name, None, scan_size
    yield "forearm sample in metres (--units auto)", "metres", "forearm", None, scan_size


def info(exe, path):
    r = subprocess.run([exe, "info", path, "--json", "--no-self-intersections"], capture_output=True, text=True)
    if r.returncode != 0:
        return None
    return json.loads(r.stdout)


def run_row(exe, label, kind, what, seed, size, scratch, reduced, extra):
    out = os.path.join(scratch, label.replace(" ", "_").replace("/", "_").replace("(", "").replace(")", ""))
    if kind == "sample":
        job = out + ".json"
        sample = {"sample": what, "sample_seed": seed}
        if reduced:
            sample["sample_triangles"] = 20000
        with open(job, "w") as f:
            json.dump({"input": sample}, f)
        args = [exe, "design", job] + size
    elif kind == "scan":
        path = os.path.join(SHARED, what)
        if not os.path.exists(path):
            return None
        args = [exe, "design", "--mesh", path, "--body-part", "lower-leg", "--thermal", "synthetic"] + size
    else:
        obj = os.path.join(scratch, "arm.obj")
        subprocess.run([exe, "sample", "forearm", "-o", obj] + (["--triangles", "20000"] if reduced else []),
                       check=True, capture_output=True)
        metres = os.path.join(scratch, "arm_m.obj")
        with open(obj) as f, open(metres, "w") as g:
            for line in f:
                if line.startswith("v "):
                    x, y, z = (float(v) / 1000 for v in line.split()[1:4])
                    g.write(f"v {x!r} {y!r} {z!r}\n")
                else:
                    g.write(line)
        args = [exe, "design", "--mesh", metres, "--body-part", "forearm", "--thermal", "synthetic"] + size
    start = time.time()
    r = subprocess.run(args + extra + ["-o", out], capture_output=True, text=True)
    row = {"label": label, "exit": r.returncode, "seconds": time.time() - start, "stderr": r.stderr[-2000:]}
    if r.returncode != 0:
        return row
    m = json.load(open(os.path.join(out, "metrics.json")))
    halves = m["halves"]
    closed = []
    for name in ("half_a.stl", "half_b.stl"):
        i = info(exe, os.path.join(out, name))
        closed.append(bool(i and i.get("closed") and i.get("manifold") and i.get("components") == 1))
    places = {(s["half"], s["seam"], s["end"]) for s in halves.get("strap_slots", [])}
    every_place = all((h, s, e) in places for h in "AB" for s in (0, 1) for e in (0, 1))
    opt, uni = m["optimized"], m.get("uniform_pattern")
    row.update({
        "closed": all(closed),
        "pins": halves["pins_per_seam"],
        "slots": [halves["slots_a"], halves["slots_b"]],
        "every_slot_place": every_place,
        "coverage_diff": None if not uni else abs(uni["coverage"] - opt["coverage"]) / opt["coverage"],
        "E_T": [opt.get("E_T"), None if not uni else uni.get("E_T")],
        "peak": opt["peak_von_mises_mpa"], "sigma_bar": m["structural"]["sigma_bar_mpa"],
        "stiffness": opt["stiffness_n_per_mm"], "fea_runs": m["structural"]["iterations"],
        "model": opt["fea"].get("model"), "pins_missed": opt["fea"].get("assembly", {}).get("pins_missed"),
        "one_piece_stiffness": opt.get("one_piece", {}).get("stiffness_n_per_mm"),
        "bosses": halves.get("pin_bosses", {}).get("max_thickness_mm", 0),
        "total_s": m["timings_s"]["total"],
        # p95 of theta - tau on the sensitive half under the optimized and the uniform cast (issue 29)
        "comfort_p95": [m["comfort"]["optimized"]["sensitive"]["p95"],
                        None if not m["comfort"]["uniform"] else m["comfort"]["uniform"]["sensitive"]["p95"]],
    })
    return row


def closes(row):
    return (row["exit"] == 0 and row["closed"] and min(row["pins"]) >= 2 and row["every_slot_place"])


def assembly_analysed(row):
    return (row["exit"] == 0 and row["model"] == "assembly" and row["pins_missed"] == 0 and
            row["one_piece_stiffness"] is not None and row["stiffness"] < row["one_piece_stiffness"])


def cooler(row):
    """The optimized cast keeps the sensitive skin cooler than the uniform one (p95 of theta - tau)."""
    opt, uni = row["comfort_p95"]
    return uni is None or opt < uni


def table(results):
    lines = ["| input | exit | halves closed, manifold | pins per seam | strap slots A / B (every end of every seam) | "
             "baseline coverage diff | E_T optimized / uniform | peak / sigma_bar, MPa (assembly) | "
             "stiffness N/mm, assembly / one piece | "
             "FEA runs | pin bosses, mm | p95 theta - tau sensitive, degC, optimized / uniform | time, s | closes |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in results:
        if row["exit"] != 0:
            msg = row["stderr"].strip().splitlines()[-1] if row["stderr"].strip() else ""
            lines.append(f"| {row['label']} | {row['exit']} | | | | | | | | | | | {row['seconds']:.1f} | no: {msg} |")
            continue
        cov = "none" if row["coverage_diff"] is None else f"{100 * row['coverage_diff']:.2f} %"
        e_t = " / ".join("-" if v is None else f"{v:.0f}" for v in row["E_T"])
        lines.append(
            f"| {row['label']} | 0 | {'yes' if row['closed'] else 'NO'} | {row['pins'][0]}, {row['pins'][1]} | "
            f"{row['slots'][0]} / {row['slots'][1]} ({'yes' if row['every_slot_place'] else 'no'}) | {cov} | {e_t} | "
            f"{row['peak']:.2f} / {row['sigma_bar']:.2f} | {row['stiffness']:.0f} / {row['one_piece_stiffness'] or 0:.0f} | "
            f"{row['fea_runs']} | "
            f"{row['bosses']:.2f} | {' / '.join('-' if v is None else f'{v:.2f}' for v in row['comfort_p95'])} | "
            f"{row['total_s']:.1f} | {'yes' if closes(row) else 'NO'} |")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--exe", default=os.path.join(ROOT, "build", "castforge"))
    p.add_argument("--reduced", action="store_true")
    p.add_argument("--check", action="store_true")
    p.add_argument("--out")
    p.add_argument("--only", help="run only the rows whose label starts with one of these (comma-separated)")
    p.add_argument("--design-args", default="", help="more flags for every castforge design run")
    a = p.parse_args()
    scratch = a.out or tempfile.mkdtemp(prefix="castforge-robustness-")
    os.makedirs(scratch, exist_ok=True)
    results = []
    for label, kind, what, seed, size in rows(a.reduced):
        if a.only and not any(label.startswith(prefix) for prefix in a.only.split(",")):
            continue
        row = run_row(a.exe, label, kind, what, seed, size, scratch, a.reduced, a.design_args.split())
        if row is None:
            print(f"skipping {label}: ../shared/data is absent (a user's clone has no shared test meshes)", flush=True)
            continue
        results.append(row)
        print(f"{label}: exit {row['exit']}, {'closes' if row['exit'] == 0 and closes(row) else 'DOES NOT CLOSE'}", flush=True)
    print(table(results))
    if a.check:
        bad = [r["label"] for r in results if not closes(r)]
        if bad:
            print("these casts do not close: " + ", ".join(bad), file=sys.stderr)
            return 1
        # At the reduced size (200 cells on 20k triangles) the pattern has too few cells to keep the
        # hottest sensitive skin open: the comfort figures are reported but only the full size must
        # show the optimized cast cooler (docs/thermal.md, "The skin temperature under the cast").
        bad = [r["label"] for r in results if not a.reduced and not cooler(r)]
        if bad:
            print("under these optimized casts the sensitive skin is not cooler (p95 of theta - tau) than under the uniform one: " +
                  ", ".join(bad), file=sys.stderr)
            return 1
        bad = [r["label"] for r in results if not assembly_analysed(r)]
        if bad:
            print("the assembly of these casts was not analysed with every pin, or not found less stiff than one piece: " +
                  ", ".join(bad), file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``report.md`` of ``mechhw build``: statistics, layering and its proof, pins, volume, supports, warnings.

Pictures are linked by relative path (``layers.png``, ``animation.gif``), written beside it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["report_md"]


def _table(head: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def report_md(res, instance, density_g_cm3: float) -> str:
    """Markdown text of the report of a ``jobs.build.BuildResult`` ``res``; ``instance`` is the
    layering instance that was solved (its node names, pairs and pins), ``density_g_cm3`` the
    filament's density for the weight estimate."""
    r = res.layering
    s = res.stats
    lines = [f"# Build report: {res.name}", "",
             "![the parts at phase 0, one panel per layer](layers.png)", "",
             "![one cycle of the parts](animation.gif)", "",
             "## Statistics (paper Table 1)", ""]
    lines += _table(["driving mechanisms", "components", "connections", "gears", "printed parts"],
                    [[s["driving_mechanisms"] if s["driving_mechanisms"] is not None else "-", s["components"],
                      s["connections"], s["gears"], s["parts"]]])
    lines += ["", "## Layers", "",
              f"- {r.count} layers for {len(instance.names)} layered nodes "
              f"({len(instance.collide)} colliding pairs, {len(instance.pin_a)} pins and shafts with "
              f"\"not between\" constraints; meshing gears are one node).",
              f"- Lower bound: the largest clique of the \"must differ\" graph has {r.lower_bound} nodes; "
              + ("every count below the answer was refuted by SAT." if r.count > r.lower_bound
                 else "the answer meets it."),
              f"- Total pin length {r.pin_length} layer steps at {r.count} layers: "
              + ("proven optimal by RC2 MaxSAT." if r.optimal and r.method == "rc2"
                 else "proven optimal by iterated SAT." if r.optimal else "not proven optimal (budget ran out)."),
              f"- Solve time {r.seconds:.3f} s.", ""]
    by_layer: dict[int, list[str]] = {}
    for n, k in res.parts.layers.items():
        by_layer.setdefault(k, []).append(n)
    rows = [[k, f"{res.parts.layer_bottom[k]:.2f}", f"{res.parts.layer_thickness[k]:.2f}", ", ".join(sorted(v))]
            for k, v in sorted(by_layer.items())]
    lines += _table(["layer", "bottom z (mm)", "thickness (mm)", "components"], rows)
    if res.meshing:
        lines += ["", "Meshing gears (same layer): " + ", ".join(f"{a}-{b}" for a, b in res.meshing) + "."]
    if res.gears:
        lines += [""] + _table(["gear", "teeth", "module (mm)", "pitch radius (mm)"],
                               [[g.name, g.teeth, g.module, f"{g.radius:.3f}"] for g in res.gears.values()])
    lines += ["", "## Pins and shafts", ""]
    lines += _table(["part", "length (mm)", "layers"],
                    [[f"`{n}`", f"{length:.2f}", "-".join(str(x) for x in span) or "-"] for n, length, span in res.pins])
    vol = np.array(list(res.volumes.values()))
    total = float(vol.sum()) / 1000.0
    lines += ["", "## Print volume", "",
              f"- {len(vol)} parts, {total:.2f} cm^3 in all: about {total * density_g_cm3:.1f} g of filament "
              f"at {density_g_cm3} g/cm^3 (solid parts, 100 % infill).",
              f"- Print profile: {res.parts.profile.name}.", ""]
    kinds: dict[str, float] = {}
    for p in res.parts.parts:
        kinds[p.kind] = kinds.get(p.kind, 0.0) + res.volumes[p.name] / 1000.0
    lines += _table(["kind", "parts", "cm^3"], [[k, sum(p.kind == k for p in res.parts.parts), f"{v:.2f}"]
                                                 for k, v in sorted(kinds.items())])
    sp = res.supports
    lines += ["", "## Supports", "",
              f"- {len(sp.walls)} support wall(s) in slots {sp.walls} of the {res.layering.count} layers (slot 0: "
              f"below the stack, k: between layers k-1 and k, {res.layering.count}: above it); "
              f"{len(sp.supported)} shaft(s) held: " + (", ".join(f"`{n}`" for n in sp.supported) or "none") + ".",
              "- Unsupported shafts: " + (", ".join(f"`{n}`" for n in sp.unsupported) or "none") + ".",
              *(f"  - `{n}`: {sp.why[n]}" for n in sp.unsupported if n in getattr(sp, "why", {})), "",
              "## Checks", "",
              f"- Every part is a watertight solid; placed by `motion.csv`, no two parts intersect at "
              f"{res.checked_phases} phases of the cycle (manifold3d boolean intersection).", "",
              "## Warnings", ""]
    lines += [f"- {w}" for w in res.warnings] or ["- none"]
    t = res.seconds
    lines += ["", "## Timings of the stages before writing (s)", ""] + _table(list(t), [[f"{v:.2f}" for v in t.values()]])
    return "\n".join(lines) + "\n"

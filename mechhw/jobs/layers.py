"""``mechhw layers``: solve an abstract layering instance (INSTANCE.json -> result JSON)."""

from __future__ import annotations

from mechhw.design import layering
from mechhw.files import layers as layers_file


def run(instance: str, out: str | None = None, method: str = "rc2") -> tuple[layering.Result, str]:
    """Solve ``instance`` (fewest layers, then least pin length); write ``out`` if given.

    Returns the result and its JSON text. Malformed files raise ``InputError`` (nothing
    is written); an unsatisfiable instance raises ``LayeringInfeasible``.
    """
    inst = layers_file.load_instance(instance)
    res = layering.solve(inst, method=method)
    text = layers_file.result_json(res)
    if out is not None:
        layers_file.save_result(res, out)
    return res, text

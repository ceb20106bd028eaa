"""Optional parts of mcaframe and the pip extra that installs each one.

The core install (``pip install mcaframe``) runs every recipe, writes MCAP recordings, replays
and exports them.  Rerun recordings need ``mcaframe[rerun]`` (rerun-sdk with pyarrow, about
0.7 GB), MP4 movies ``mcaframe[mp4]`` (imageio-ffmpeg).  Asking for a part that is not installed
gives one message naming the extra, never a traceback.
"""
from __future__ import annotations

import ast
import pathlib

from .errors import UserError

#: top-level module -> (extra, what needs it)
EXTRAS = {
    "rerun": ("rerun", "Rerun recordings (.rrd: outputs.rerun, mcaframe convert, replay of .rrd)"),
    "pyarrow": ("rerun", "Rerun recordings (.rrd)"),
    "imageio_ffmpeg": ("mp4", "MP4 movies (mcaframe replay --movie run.mp4)"),
}


def missing_extra_message(module: str) -> str | None:
    """The message for a missing optional module, or None when ``module`` is not optional."""
    top = (module or "").split(".")[0]
    if top not in EXTRAS:
        return None
    extra, what = EXTRAS[top]
    return (f"{what} need the '{top}' package, which is not installed; install it with: "
            f"pip install \"mcaframe[{extra}]\"")


def _declared_options(module_file: str, class_name: str):
    """The ``options`` tuple of ``class_name`` in ``module_file``, read from its source text
    (the module itself cannot be imported without the missing package)."""
    try:
        tree = ast.parse(pathlib.Path(module_file).read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ClassDef) and node.name == class_name:
                for st in node.body:
                    if isinstance(st, ast.Assign) and any(getattr(t, "id", "") == "options"
                                                          for t in st.targets):
                        return tuple(ast.literal_eval(st.value))
    except (OSError, SyntaxError, ValueError):
        pass
    return None


def missing_recorder(name: str, module: str, class_name: str, error: ImportError):
    """A stand-in recorder class for ``[outputs] <name>`` when its package is missing: it keeps
    the recorder's option keys (so they stay valid keys) and raises one UserError, naming the
    extra, when a recipe asks for it."""
    import importlib.util

    spec = importlib.util.find_spec(module)
    opts = _declared_options(spec.origin, class_name) if spec and spec.origin else None
    missing = getattr(error, "name", None) or name
    extra = EXTRAS.get(missing.split(".")[0], (name, ""))[0]
    text = (f"a {name} recording needs the [{extra}] extra (the '{missing}' package is not "
            f"installed); install it with: pip install \"mcaframe[{extra}]\"")

    class Missing:
        options = opts
        suffix = ""

        def __init__(self, path, options, run_info):
            raise UserError(text, key=f"outputs.{name}", value=str(pathlib.Path(path).name),
                            allowed=f"leave outputs.{name} out, or install the extra")

    Missing.name = name
    Missing.__name__ = f"Missing{class_name}"
    return Missing

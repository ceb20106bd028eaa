"""The step template: the source of the kernel that :func:`mcaframe.kernel.compose`
specialises, as six parts of one module (see ``config.py``).  ``source()`` joins them."""
from pathlib import Path

PARTS = ("config", "rows", "contact", "cores", "passes", "step")
_HERE = Path(__file__).parent
_DROP = (("# >>> part header", "# <<< part header"), ("# >>> part footer", "# <<< part footer"))


def files() -> list[Path]:
    return [_HERE / f"{p}.py" for p in PARTS]


def source() -> str:
    """The template as one module: the parts in order, each without its header and footer
    (the lines that chain the parts when one is imported on its own)."""
    out = []
    for f in files():
        keep = True
        for line in f.read_text(encoding="utf-8").splitlines():
            s = line.strip()
            if any(s == a for a, _ in _DROP):
                keep = False
            elif any(s == b for _, b in _DROP):
                keep = True
            elif keep:
                out.append(line)
        out.append("")
    return "\n".join(out) + "\n"

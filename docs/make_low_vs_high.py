"""The README's low- vs high-wear figure: the end-of-pass panels of two runs side by side.

    mcaframe run recipes/asperity_contact.toml --out out/low  --set laws.adhesion.stress='"92 MPa"'
    mcaframe run recipes/asperity_contact.toml --out out/high --set laws.adhesion.stress='"874 MPa"'
    python docs/make_low_vs_high.py out/low out/high docs/img/asperity_low_vs_high.png

It crops the contact region of the "end" column (plastic strain above, bond network below) of
each run's ``structure.png`` and labels it with the run's sigma_0 and regime from
``summary.json``.
"""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(low, high, out):
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5))
    for col, run in enumerate((Path(low), Path(high))):
        img = plt.imread(run / "structure.png")
        h, w = img.shape[:2]
        x = slice(int(0.66 * w), int(0.83 * w))
        for row, (y0, y1) in enumerate(((0.19, 0.37), (0.67, 0.85))):
            ax = axes[row, col]
            ax.imshow(img[int(y0 * h):int(y1 * h), x])
            ax.axis("off")
        s = json.loads((run / "summary.json").read_text())
        sig = s["recipe"]["laws"]["adhesion"]["stress"]
        axes[0, col].set_title(f"sigma_0 = {sig}: {s['regime']} wear ({s['regime_detail']}),\n"
                               f"{s['fragments']} fragments, {s['broken_bonds']} broken bonds "
                               "(end of the pass)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=130)


if __name__ == "__main__":
    main(*sys.argv[1:4])

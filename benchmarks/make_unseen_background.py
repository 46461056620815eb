"""A background never used in training (a user's own file): shaded relief of matplotlib's sample DEM.

    python benchmarks/make_unseen_background.py [OUT.png]     # default: unseen_terrain.png
    sourceseek evaluate --frames 40 --backgrounds unseen_terrain.png --regime clean --regime mild --regime harsh \\
        --regime low_light@2 --regime defocus@2 --regime motion_blur@1 --regime occluded --out runs/unseen

The result on 2026-12-20 is benchmarks/perception_table1_unseen.md.
"""

import sys

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import cbook
from matplotlib.colors import LightSource
from PIL import Image


def main(out: str = "unseen_terrain.png") -> None:
    z = cbook.get_sample_data("jacksboro_fault_dem.npz")["elevation"]
    rgb = LightSource(azdeg=315, altdeg=45).shade(z, cmap=plt.cm.gist_earth, vert_exag=0.05, blend_mode="overlay")
    Image.fromarray((np.clip(rgb[..., :3], 0, 1) * 255).astype(np.uint8)).save(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:2])

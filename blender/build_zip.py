#!/usr/bin/env python3
"""Builds the installable add-on: a zip holding skinfit_blender/ (Edit ▸ Preferences ▸ Add-ons
▸ Install…). Usage: python3 blender/build_zip.py [OUT.zip] (default: target/skinfit_blender.zip).
The zip is the same bytes for the same sources (fixed timestamps, sorted names)."""

import os
import sys
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE = "skinfit_blender"


def build(out):
    source = os.path.join(HERE, PACKAGE)
    names = sorted(f for f in os.listdir(source) if f.endswith(".py"))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name in names:
            info = zipfile.ZipInfo(f"{PACKAGE}/{name}", date_time=(2024, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with open(os.path.join(source, name), "rb") as f:
                z.writestr(info, f.read())
    return out


if __name__ == "__main__":
    default = os.path.join(HERE, "..", "target", "skinfit_blender.zip")
    print(build(sys.argv[1] if len(sys.argv) > 1 else default))

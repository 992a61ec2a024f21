"""Builds the installable add-on zip: target/blender/layermesh_blender.zip (Blender: Edit >
Preferences > Add-ons > Install...).

    python3 bindings/blender/build_zip.py [--no-vendor] [-o ZIP]

By default the zip carries a copy of the layermesh package this Python imports (its .py files
and liblayermesh.so, from `pip install ./bindings/python`) as layermesh_blender/_vendor/, so
it works in a Blender whose Python does not see that package; Blender's own numpy is used.
With --no-vendor the add-on imports layermesh from Blender's sys.path instead."""

import argparse
import os
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=os.path.join(ROOT, "target", "blender", "layermesh_blender.zip"))
    ap.add_argument("--no-vendor", action="store_true", help="leave the layermesh package out")
    args = ap.parse_args()
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    addon = os.path.join(HERE, "layermesh_blender")
    with zipfile.ZipFile(args.output, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(os.listdir(addon)):
            if name.endswith(".py"):
                z.write(os.path.join(addon, name), f"layermesh_blender/{name}")
        if not args.no_vendor:
            import layermesh

            pkg = os.path.dirname(layermesh.__file__)
            lib = os.path.realpath(layermesh.LIBRARY_PATH)
            for name in sorted(os.listdir(pkg)):
                if name.endswith(".py") or name == "py.typed":
                    z.write(os.path.join(pkg, name), f"layermesh_blender/_vendor/layermesh/{name}")
            # The library the package loads (its own copy, or LAYERMESH_LIB's), under the name
            # the package looks for next to itself.
            z.write(lib, "layermesh_blender/_vendor/layermesh/liblayermesh.so")
            print(f"vendored {pkg} and {lib}")
    print(f"wrote {args.output} ({os.path.getsize(args.output)} bytes)")


if __name__ == "__main__":
    main()

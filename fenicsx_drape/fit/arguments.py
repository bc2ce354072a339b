"""The ``fit`` verb's command-line arguments (argparse only, no numerics: cheap to import)."""

from __future__ import annotations


def add_fit_parser(sub):
    """Add ``fit shear`` and ``fit bending`` to the sub-parsers ``sub`` of the command line."""
    p = sub.add_parser("fit", help="material parameters from test data (docs/fit.md)")
    fit = p.add_subparsers(dest="fit_test", required=True)
    s = fit.add_parser("shear", help="C12 from bias-extension or picture-frame data")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--bias-extension", metavar="CSV", help="force–displacement curve")
    src.add_argument("--picture-frame", metavar="CSV",
                     help="frame force–displacement or shear force–shear angle curve")
    s.add_argument("--length", type=float, metavar="H", help="bias extension: specimen length "
                                                            "between the clamps [mm]")
    s.add_argument("--width", type=float, metavar="W", help="bias extension: specimen width [mm]")
    s.add_argument("--side", type=float, metavar="L", help="picture frame: frame side [mm]")
    form = s.add_mutually_exclusive_group()
    form.add_argument("--degree", type=int, default=4, help="degree of the C12 polynomial "
                                                            "(default 4)")
    form.add_argument("--table", type=int, nargs="?", const=6, default=None, metavar="NODES",
                      help="fit a C12 table with NODES equally spaced nodes (default 6) instead")
    s.add_argument("--max-shear", type=float, default=None, metavar="DEG",
                   help="use only the data up to this shear angle")
    _common(s)
    b = fit.add_parser("bending", help="D11, D22 from cantilever tests")
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--peirce", metavar="CSV", help="overhang lengths at the 41.5° chord")
    src.add_argument("--profile", metavar="CSV", help="measured cantilever profiles")
    b.add_argument("--areal-density", type=float, required=True, metavar="RHO",
                   help="areal density [t/mm²] (630 g/m² = 6.3e-10)")
    b.add_argument("--gravity", type=float, default=9810.0, metavar="G",
                   help="gravitational acceleration [mm/s²] (default 9810)")
    b.add_argument("--angle", type=float, default=41.5, metavar="DEG",
                   help="Peirce: chord angle of the instrument (default 41.5)")
    _common(b)
    return p


def _common(s):
    s.add_argument("--output", "-o", default=None, metavar="DIR",
                   help="directory of the PNG, TOML and JSON files (default: the CSV's)")
    s.add_argument("--quiet", "-q", action="store_true", help="no report")

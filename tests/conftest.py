"""Test configuration: run from the project root, import tests/references.py by name."""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
os.chdir(ROOT)          # scenes are referenced as demos/*.toml

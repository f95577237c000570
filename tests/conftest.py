import os
import sys

# Tests import the add-on package from the project root (`import addon.solver`).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

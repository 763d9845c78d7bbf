# Conda route (Windows, macOS, Linux):  conda env create -f environment.yml && conda activate bblab
# Keep this list in step with pyproject.toml: tests/test_packaging.py fails when they disagree.
name: bblab
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  # runtime
  - control>=0.10.1
  - numpy>=1.24
  - scipy>=1.10
  - sympy>=1.12
  - matplotlib>=3.7
  - ipywidgets>=8.0
  - nbval>=0.11
  - pyserial>=3.5
  - numba>=0.59
  - threadpoolctl>=3.1
  # lab extra
  - jupyterlab>=4.0
  # test extra
  - pytest>=7.4
  - hypothesis>=6.80
  - ipykernel>=6.25
  - nbclient>=0.8
  - nbformat>=5.9
  - ruff>=0.5
  - playwright>=1.40
  - pip:
      - -e .

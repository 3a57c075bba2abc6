# Conda environment for the SPL study: Python from conda, every package pinned by the lock.
#   conda env create -f environment/environment.yml && conda activate spl
#   pip install --no-deps -e .
name: spl
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - libusb   # system library open3d and torch load at import
  - pip:
      - -r requirements-lock.txt

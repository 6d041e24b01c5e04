# conda env create -f environment.yml && conda activate ddmp
# conda-forge ships prebuilt torch-scatter, so conda users get it without a source build.
name: ddmp
channels:
  - pytorch
  - pyg
  - conda-forge
dependencies:
  - python=3.11
  - pytorch>=2.1
  - pyg>=2.5
  - pytorch-scatter
  - numpy
  - scipy
  - pyyaml
  - tqdm
  - pytest
  - matplotlib
  - pip
  - pip:
      - libigl>=2.6
      - -e .[viewer,ray]

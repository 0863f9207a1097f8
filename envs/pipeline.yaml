# A conda environment for every rule (used with --software-deployment-method conda); the
# package itself comes from this checkout.
channels:
  - conda-forge
dependencies:
  - python>=3.11
  - pip
  - pip:
      - -e ..

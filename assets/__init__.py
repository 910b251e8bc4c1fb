"""The project's own files: robot profiles (robots/), scenarios (scenarios/), case files
(cases/). Installed as the package data of `workbench.project_assets` (pyproject.toml maps
that package to this folder), so that an installed workbench finds them through
importlib.resources as a checkout does; see `workbench.files.PROJECT_ASSETS`."""

"""What a wheel ships: every package folder of bitshox_ti is listed in pyproject.toml (the list is
explicit, for the bundled stages' folder mapping), and the data files are where the code reads them."""

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _config() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_folder_is_shipped():
    listed = set(_config()["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "bitshox_ti").rglob("__init__.py")}
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    assert "bitshox_ti.stages" in listed and _config()["package-dir"]["bitshox_ti.stages"] == "stages"


def test_package_data_globs_match_the_files_the_code_reads():
    data = _config()["package-data"]
    assert data["bitshox_ti.model"] == ["presets/*.toml"] and any((REPO / "bitshox_ti/model/presets").glob("*.toml"))
    assert any((REPO / "stages").glob("*.toml"))

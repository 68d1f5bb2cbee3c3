"""What a wheel install gets: every package, the shipped scenarios and the docs reports link to."""
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("autopilot", "sim", "gcs_tools")
             for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts}
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"
    assert config["package-dir"] == {"tri_ftc_scenarios": "scenarios", "tri_ftc_docs": "docs"}


def test_shipped_scenarios_and_docs_resolve_by_name():
    from importlib import resources

    from sim.scenario import load_scenario, shipped_scenarios

    assert "paper_table1" in shipped_scenarios()
    assert load_scenario("paper_table1").name == "paper_table1"
    assert resources.files("tri_ftc_docs").joinpath("physics.md").is_file()

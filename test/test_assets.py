"""One function finds the shipped files in a checkout, a wheel and a colcon install."""

from pathlib import Path

import pytest

from vidpred_ros import assets
from vidpred_ros.errors import InputError


def shipped(folder: Path) -> Path:
    for name in ("models", "config", "bags"):
        (folder / name).mkdir(parents=True)
    (folder / "package.xml").write_text("<package/>")
    return folder


def package(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text("")
    return folder


def test_a_checkout_a_wheel_and_a_colcon_install(tmp_path: Path) -> None:
    checkout = shipped(tmp_path / "checkout")
    assert assets.find_share(package(checkout / "vidpred_ros"), "") == checkout
    wheel = package(tmp_path / "venv" / "lib" / "python3.11" / "site-packages" / "vidpred_ros")
    carried = shipped(wheel / "share")
    assert assets.find_share(wheel, "") == carried
    colcon = tmp_path / "install"
    installed = package(colcon / "lib" / "python3.12" / "site-packages" / "vidpred_ros")
    share = shipped(colcon / "share" / "vidpred_ros")
    assert assets.find_share(installed, "") == share


def test_elsewhere_the_ament_prefixes_and_otherwise_an_error_naming_where_it_looked(tmp_path: Path) -> None:
    stray = package(tmp_path / "somewhere" / "vidpred_ros")
    prefix = tmp_path / "prefix"
    with pytest.raises(InputError, match=r"the shipped files .* were not found; looked in .*somewhere"):
        assets.find_share(stray, str(prefix))
    share = shipped(prefix / "share" / "vidpred_ros")
    assert assets.find_share(stray, f"/nonexistent:{prefix}") == share


def test_a_folder_that_merely_has_models_and_config_is_not_taken_for_ours(tmp_path: Path) -> None:
    site = tmp_path / "site-packages"
    (site / "models").mkdir(parents=True)
    (site / "config").mkdir()
    with pytest.raises(InputError):
        assets.find_share(package(site / "vidpred_ros"), "")


def test_this_checkout_has_the_design_cards_top_level() -> None:
    root = Path(__file__).resolve().parents[1]
    assert assets.SHARE == root
    for name in ("package.xml", "setup.py", "README.md", "vidpred_ros", "models", "config", "test", "bags"):
        assert (root / name).exists(), name
    assert assets.DEFAULT_MODEL.is_file() and assets.STOCHASTIC_MODEL.is_file() and assets.sample_bag("novel").is_dir()


def test_a_model_is_a_file_or_a_shipped_name() -> None:
    assert assets.model_path(None) == assets.model_path("") == assets.DEFAULT_MODEL
    assert assets.model_path("cdna_sv2p_small") == assets.STOCHASTIC_MODEL
    assert assets.model_path(str(assets.DEFAULT_MODEL)) == assets.DEFAULT_MODEL
    with pytest.raises(InputError, match=r"no shipped model 'cdna_big'.*'cdna_small', 'cdna_sv2p_small'"):
        assets.model_path("cdna_big")
    with pytest.raises(InputError, match="model missing.safetensors does not exist"):
        assets.model_path("missing.safetensors")

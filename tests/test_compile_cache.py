"""experiments.compile_cache: where the command line's persistent JAX compilation cache lives, and its off
switches (the flag and the environment variable)."""

import argparse
import pathlib

from experiments import compile_cache
from experiments.cli import build_parser


def test_cache_dir_follows_xdg_and_the_override():
    home = pathlib.Path.home()
    assert compile_cache.cache_dir({}) == home / ".cache" / "jaxneat-arm" / "jax"
    assert compile_cache.cache_dir({"XDG_CACHE_HOME": "/tmp/xdg"}) == pathlib.Path("/tmp/xdg/jaxneat-arm/jax")
    assert compile_cache.cache_dir({compile_cache.ENV: "~/elsewhere"}) == home / "elsewhere"
    for off in ("0", "off", "OFF", "false", "no"):
        assert compile_cache.cache_dir({compile_cache.ENV: off, "XDG_CACHE_HOME": "/tmp/xdg"}) is None


def test_the_flag_turns_it_off_and_the_default_is_on(monkeypatch, tmp_path):
    assert build_parser().parse_args(["--no-compile-cache", "list"]).no_compile_cache
    assert not build_parser().parse_args(["list"]).no_compile_cache
    assert build_parser().parse_args(["run", "quick", "--no-compile-cache"]).no_compile_cache  # after it too
    assert not build_parser().parse_args(["run", "quick"]).no_compile_cache
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "cache"))
    assert compile_cache.configure(argparse.Namespace(no_compile_cache=True)) is None
    import jax

    before = jax.config.jax_compilation_cache_dir
    try:
        assert compile_cache.configure(argparse.Namespace(no_compile_cache=False)) == tmp_path / "cache"
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cache")
    finally:
        jax.config.update("jax_compilation_cache_dir", before)

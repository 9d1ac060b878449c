"""Shim for colcon's ament_python build: all metadata lives in pyproject.toml.

``colcon build --symlink-install`` runs ``setup.py develop`` from ``build/lmc/`` where pyproject.toml is
missing; link it next to this file when absent.
"""
import os

from setuptools import setup

_here = os.path.dirname(os.path.abspath(__file__))
_src = os.path.realpath(os.path.join(_here, "pyproject.toml"))
if not os.path.exists(os.path.join(os.getcwd(), "pyproject.toml")) and os.path.exists(_src):
    try:
        os.symlink(_src, os.path.join(os.getcwd(), "pyproject.toml"))
    except OSError:
        pass

setup()

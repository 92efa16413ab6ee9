"""The wheel carries a compiled library for this platform, but no Python extension: it is tagged
py3-none-<platform>, so pip installs it on this platform's every Python and nowhere else.
scripts/build_wheel.sh puts libphasornet_ops.so beside __init__.py before building."""

from setuptools import setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools.dist import Distribution


class PlatformWheel(bdist_wheel):
    def finalize_options(self):
        super().finalize_options()
        self.root_is_pure = False

    def get_tag(self):
        _, _, platform = super().get_tag()
        return "py3", "none", platform


class WithLibrary(Distribution):
    def has_ext_modules(self):
        return True


setup(cmdclass={"bdist_wheel": PlatformWheel}, distclass=WithLibrary)

"""zuav's version, in a module of its own: zuav's modules import it from here, not from
the package, so that they work when ``import zuav`` finds a directory named zuav beside
a script (a clone, say) as a namespace package before the installed package's own
finder (a setuptools editable install): its submodules still come from the install."""

__version__ = "0.1.0"

"""The FMI versions gpi-cosim supports, the adapters of each, and the one reader of an
FMU's version.

:data:`FMI_VERSIONS` is the table: each supported version of the standard, what its
``fmiVersion`` attribute may say, how it names this platform's binaries and which adapter
of :mod:`gpi_cosim.fmi.adapters` opens it through each interface. Every other number
(``plant.fmi_version``, ``--fmi-version``, ``model.fmi_versions``) comes from
:data:`NUMBERS`. :func:`fmi_version` is the only code that reads ``fmiVersion``: an FMU
of any other version (FMI 1.0, ``"4.0"``, none) is refused in one
:class:`~gpi_cosim.errors.FmuError` line naming the file and the fix, by every path that
reads a model description (:func:`gpi_cosim.fmi.description.read_description` asks it
before anything else is read).

What ``fmiVersion`` may say is the standard's own rule: FMI 2.0's schema fixes it to
``"2.0"``; FMI 3.0's allows ``"3.x"`` (the pattern ``3[.](.*)``: ``"3.0"``,
``"3.0.1"``, ``"3.0-rc.2"``).

Imports: errors; fmi.adapters and fmpy on first use of an adapter or a platform name.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from gpi_cosim.errors import FmuError

__all__ = ["FIX", "FMI_VERSIONS", "NUMBERS", "FmiVersion", "fmi_version", "fmi_version_named",
           "supported"]


@dataclass(frozen=True)
class FmiVersion:
    """One supported version of the FMI standard.

    Parameters
    ----------
    number : int
        Its major number, as scenarios and the CLI give it (``plant.fmi_version = 3``).
    name : str
        Its name, as ``fmiVersion`` states it and messages print it (``"3.0"``).
    prefix : str
        How every ``fmiVersion`` of this version begins, when the standard allows more
        than ``name`` (FMI 3.0's ``"3."``); ``""`` if only ``name`` is allowed.
    platform_attribute : str
        The fmpy attribute naming this platform as the version's ``binaries/`` folder
        does (``"platform"``: ``linux64``; ``"platform_tuple"``: ``x86_64-linux``).
    adapters : dict of str to str
        Interface (``"cs"``, ``"me"``) -> the class of :mod:`gpi_cosim.fmi.adapters`
        that opens it.
    """

    number: int
    name: str
    prefix: str
    platform_attribute: str
    adapters: dict[str, str] = field(default_factory=dict)

    def states(self, text: str) -> bool:
        """Whether an ``fmiVersion`` attribute of ``text`` is this version."""
        return text == self.name or bool(self.prefix) and text.startswith(self.prefix)

    def adapter(self, interface: str) -> type:
        """The adapter class opening this version through ``interface`` (``"cs"``, ``"me"``)."""
        module = importlib.import_module("gpi_cosim.fmi.adapters")
        return getattr(module, self.adapters[interface])

    def platform(self) -> str:
        """This platform as the version's ``binaries/`` folder names it."""
        import fmpy

        return getattr(fmpy, self.platform_attribute)


#: The supported versions, by major number.
FMI_VERSIONS: dict[int, FmiVersion] = {
    2: FmiVersion(2, "2.0", "", "platform",
                  {"cs": "Fmi2CoSimulation", "me": "Fmi2ModelExchange"}),
    3: FmiVersion(3, "3.0", "3.", "platform_tuple",
                  {"cs": "Fmi3CoSimulation", "me": "Fmi3ModelExchange"}),
}

#: Their major numbers, ``(2, 3)``: the values ``plant.fmi_version``, ``--fmi-version``
#: and ``model.fmi_versions`` accept.
NUMBERS: tuple[int, ...] = tuple(FMI_VERSIONS)


def supported(joiner: str = "and") -> str:
    """The supported versions for messages: ``"FMI 2.0 and 3.0"`` (or ``"2.0 or 3.0"``)."""
    names = [v.name for v in FMI_VERSIONS.values()]
    return f"FMI {', '.join(names[:-1])} {joiner} {names[-1]}" if len(names) > 1 \
        else f"FMI {names[0]}"


#: What to do with an FMU of another version.
FIX = f"gpi-cosim supports {supported()}; re-export the FMU as {supported('or')}"


def fmi_version_named(text: str | None, source=None) -> FmiVersion:
    """The supported version an ``fmiVersion`` attribute states, or an error.

    Parameters
    ----------
    text : str or None
        The attribute's value; None when the model description has none.
    source : path-like, optional
        The FMU the errors name.

    Returns
    -------
    FmiVersion

    Raises
    ------
    FmuError
        If ``text`` is None, empty or no supported version (FMI 1.0, ``"4.0"``, ...),
        with ``source``, ``key="fmiVersion"`` and the fix.

    Examples
    --------
    >>> fmi_version_named("3.0").number
    3
    >>> try:
    ...     fmi_version_named("1.0", "old.fmu")
    ... except FmuError as error:
    ...     print(error.source, error.key, error.problem, sep=" | ")
    old.fmu | fmiVersion | '1.0' is not a supported FMI version
    """
    for version in FMI_VERSIONS.values():
        if text and version.states(text.strip()):
            return version
    problem = ("modelDescription.xml states no FMI version" if text is None or not text.strip()
               else f"{text!r} is not a supported FMI version")
    raise FmuError(problem, source=source, key="fmiVersion", fix=FIX)


def fmi_version(description, source=None) -> FmiVersion:
    """The supported version of a model description (fmpy's), or an :class:`FmuError`.

    Parameters
    ----------
    description : fmpy.model_description.ModelDescription
        The FMU's model description.
    source : path-like, optional
        The FMU the error names.
    """
    return fmi_version_named(getattr(description, "fmiVersion", None), source)


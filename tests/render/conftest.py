"""Rendering tests share a process with the torch-based vision tests.

Loading torchvision's compiled ops *after* Mesa's EGL driver is in the process crashes
(segmentation fault in the torchvision import; the reverse order is fine). pytest imports
every conftest before running a test, so importing torchvision here, when it is
installed, makes the whole suite safe whatever the test order.
"""

try:  # pragma: no cover - depends on the extras installed
    import torchvision.ops  # noqa: F401
except ImportError:
    pass

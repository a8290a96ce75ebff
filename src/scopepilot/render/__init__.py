"""The rendered endoscope view (MuJoCo, headless): scene, renderer, optics, labels and data sets.

Importing this package picks the GL back end first (:mod:`scopepilot.render.gl`), so import
it before anything else imports :mod:`mujoco`.
"""

from scopepilot.render.gl import GL_BACKEND  # noqa: F401  (must run before mujoco is imported)

"""mca_fem/mca.

Importing the package limits how long a waiting Numba (libgomp) thread spins, before any
kernel loads the threading layer (:func:`mca_fem.mca.threads.limit_spinning`, issue 19).
"""

from mca_fem.mca import threads as _threads  # noqa: F401  (sets GOMP_SPINCOUNT at import)

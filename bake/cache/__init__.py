# Numba kernels are defined in this package: key their cache on every source they are
# compiled from (`bake.kernel_cache`) before the first one is decorated.
from bake import kernel_cache

kernel_cache.register()

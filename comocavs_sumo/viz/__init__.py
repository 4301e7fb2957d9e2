"""Pictures (layer 8): the ring from above, time-space diagrams, result charts and training curves.

Headless: the Agg backend is chosen here, before any module of the package loads pyplot.
Nothing below this layer imports it.
"""

import matplotlib

matplotlib.use("Agg")

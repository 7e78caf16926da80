"""Imported last by the study's fork server only (cluster.WORKER_IMPORTS), never elsewhere:
moves every object the preload made to the collector's permanent generation (gc.freeze's
documented use in a server that forks: the workers' collections neither traverse these objects
nor copy their pages) and restores the collector's thresholds, which
cosim.study.worker_preload (imported first) changed; the local workers are forked after it."""
import gc

from cosim.study.worker_preload import THRESHOLDS

gc.freeze()
gc.set_threshold(*THRESHOLDS)

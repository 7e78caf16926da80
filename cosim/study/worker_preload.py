"""Imported first by the study's fork server only (cluster.WORKER_IMPORTS), never elsewhere:
the local worker processes forked from it ignore SIGINT. Ctrl-C on a terminal goes to the
whole process group; ``modalcat study`` itself stops them (quietly, keeping the finished
variants), so a worker hit by it would only print a KeyboardInterrupt traceback.

It also stops the garbage collector's full collections for the imports that follow, until
cosim.study.worker_preloaded (imported last) freezes what they made and restores them: each
full collection traverses every object imported so far (~200 000 in the end), and they were
~5 % of the fork server's ~1.1 s; the young collections still free the imports' garbage (the
memory stays that of a plain import: with the collector off, it was 0.3-0.6 MB more)."""
import gc
import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
THRESHOLDS = gc.get_threshold()          # restored by cosim.study.worker_preloaded
gc.set_threshold(THRESHOLDS[0], THRESHOLDS[1], 2 ** 30)

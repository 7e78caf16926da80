"""Imported first by the study's fork server only (cluster.WORKER_IMPORTS), never elsewhere:
the local worker processes forked from it ignore SIGINT. Ctrl-C on a terminal goes to the
whole process group; ``modalcat study`` itself stops them (quietly, keeping the finished
variants), so a worker hit by it would only print a KeyboardInterrupt traceback."""
import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)

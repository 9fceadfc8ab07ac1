"""Imported by the conversion's fork server only (its preload list, ``convert._worker_pool``): from then on
the server dies with the converting process that started it.

Python's fork server otherwise outlives a converting process killed by SIGKILL for as long as one of its
workers is busy (e.g. blocked reading a bag), and so does that worker, which dies only with the server.
"""

from vidpred_ros.data.convert import die_with_parent

die_with_parent()

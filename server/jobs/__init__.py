"""Grasp jobs: state in the database (store), the work (execute), runners (local pool, Celery), watchdog."""

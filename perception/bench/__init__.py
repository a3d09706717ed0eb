"""The perception benchmark (an entry point: ``python -m perception.bench``; see its
``__main__``). Nothing here is imported by the perception library."""

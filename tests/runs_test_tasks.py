"""Tasks for ``lflh_drake.runs`` tests, in a module light enough for spawned workers."""

import os


def exit_on_two(task: int) -> dict:
    """A result for every task but 2, whose worker process dies."""
    if task == 2:
        os._exit(3)
    return {"task": task}

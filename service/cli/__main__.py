"""``python -m turncal.service.cli``: the same as the ``turncal`` command."""

from turncal.service.cli import app

app(prog_name="turncal")

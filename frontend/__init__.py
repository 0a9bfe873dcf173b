"""The operators' dashboard: static HTML, CSS and JavaScript, served by ``backend.api.routes.ui``.

No Python lives here; the module exists so the files ship as package data.
"""

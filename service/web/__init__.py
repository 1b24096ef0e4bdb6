"""The web study browser served by the API process under ``/ui/``: sign-in with a project
token (:mod:`service.web.sessions`), the pages' data (:mod:`service.web.pages`), the routes
(:mod:`service.web.routes`), Jinja2 templates and static assets (no CDN, no external font)."""

"""Thin routes: open the transaction, call service.repository / service.studies, commit,
map None to 404, and return a schema."""

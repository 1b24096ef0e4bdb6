"""Request and response models of the HTTP API (pydantic v2).

Inputs (``*Create``) forbid unknown fields, so a misspelt field is a 422 naming it; outputs
(``*Read``, ``Page``) ignore extra attributes, so older clients keep reading responses that
gain fields. Every field's description states its unit (SI unless the name says otherwise).
"""

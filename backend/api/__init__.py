"""The REST API: the routes (parse a request, call one service, serialize), their dependencies
(the session, the caller's token and scope), the pydantic schemas and serializers, the security
middleware and the offline API documentation."""

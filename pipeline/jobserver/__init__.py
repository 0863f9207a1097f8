"""The fork server that runs the workflow's jobs in pre-imported processes: the client
(``client``), the server (``server``) and the application's hook (``app``)."""

"""The fork server that runs the workflow's jobs in pre-imported processes (client, server, the application's hook)."""

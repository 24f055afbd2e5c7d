"""One module per motion source; the module name is the registry key and the ``conf/data`` YAML stem."""

"""celltool's built-in plugins: each is a plugin exactly like a third party's.

Installed as the import package ``celltool_plugins``; the host lists them by name in
``celltool.plugins.DEFAULT_PLUGINS`` and never imports them otherwise.
"""

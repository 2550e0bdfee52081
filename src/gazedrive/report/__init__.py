"""What a person reads: the report (Markdown and HTML with figures) and the episode viewer."""

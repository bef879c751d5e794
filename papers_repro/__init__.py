"""Paper reproductions and studies run by ``neuroadapt reproduce <id>`` (one subpackage per id)."""

# The two commands of the README. Both install what they need first (scripts/bootstrap).
.PHONY: demo test lint slow bootstrap
bootstrap:
	./scripts/bootstrap
demo: bootstrap
	.venv/bin/prefnav demo
test: bootstrap
	.venv/bin/ruff check src tests
	.venv/bin/python -m pytest -n 2 --dist loadfile
slow: bootstrap
	.venv/bin/python -m pytest -m slow

# The live dashboard's browser test (tests/test_dashboard_browser.py) drives Debian's
# Chromium (/usr/bin/chromium, apt package chromium) with Playwright's Python package
# (a dev dependency in pyproject.toml). Playwright never downloads a browser of its own:
# PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD is set for everything make runs, and nothing here
# runs `playwright install`. Idempotent: apt runs only when the binary is missing.

export PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD := 1
DASHBOARD_CHROMIUM := /usr/bin/chromium

.PHONY: dashboard-tools
TEST_DEPS += dashboard-tools

dashboard-tools:
	@if [ ! -x $(DASHBOARD_CHROMIUM) ]; then \
	  echo "dashboard: installing Debian's chromium"; \
	  apt-get update && apt-get install -y --no-install-recommends chromium; \
	fi

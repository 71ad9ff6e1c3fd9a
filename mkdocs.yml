# Documentation site:  mkdocs serve  (http://127.0.0.1:8000)   |   mkdocs build --strict
# MkDocs + Material rather than Sphinx: Sphinx is the habit for libraries documented from their
# docstrings (numpy, scipy); this is an application whose readers need tutorials and how-tos in
# Markdown, documented the way FastAPI and pydantic (which the service is built on) document
# themselves, and its reference comes from data tables (parameter schema, metric catalogue,
# OpenAPI, argparse) that a small hook renders, not from docstrings.
site_name: Tumbleweed swarm viewpoint service
site_description: Monte Carlo simulation of wind-driven Tumbleweed rover swarms on Mars, an HTTP service and a Capella bridge
docs_dir: docs
site_dir: build/site   # build/ is git-ignored
# relative links and no site_url: the built site works from file:// and any prefix
use_directory_urls: false
strict: true

# the hook renders docs/reference/{parameters,metrics,http-api,cli}.md from the code at build time
hooks:
  - docs/_hooks/reference.py
exclude_docs: |
  _hooks/

theme:
  name: material
  font: false          # no Google Fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: deep orange
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: deep orange
      toggle: {icon: material/brightness-4, name: light mode}

plugins:
  - search             # built in, runs in the browser; nothing fetched at build time

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - md_in_html
  - def_list
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - First run and its products: tutorials/first-run.md
      - The service and the dashboard: tutorials/service.md
      - "Capella: from init to results": tutorials/capella.md
      - A trade study: tutorials/trade-study.md
      - An optimisation: tutorials/optimisation.md
      - Adding a worker host: tutorials/worker-host.md
  - How-to:
      - Use the Mars Climate Database: how-to/mcd.md
      - Use your own terrain: how-to/terrain.md
      - API keys and teams: how-to/api-keys.md
      - Retention and disk budget: how-to/retention.md
  - Reference:
      - Overview: reference/index.md
      - Parameters: reference/parameters.md
      - Metric catalogue: reference/metrics.md
      - HTTP API: reference/http-api.md
      - Command line: reference/cli.md
  - Explanation:
      - How the service works: service.md
      - Physics and verification: physics.md
      - Climate validation: climate-validation.md
  - Benchmarks: benchmarks.md
  - Development: development.md

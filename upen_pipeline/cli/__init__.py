"""The command lines of the product, one thin module each (`python -m upen_pipeline.cli.NAME`)."""

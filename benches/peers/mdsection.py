"""Rewrites one marked section of a markdown file (no dependencies beyond Python)."""


def splice_section(doc_path, name, text):
    """Replaces the text between `<!-- BEGIN name -->` and `<!-- END name -->` in the markdown
    file `doc_path` (appending the marked section when it is absent), leaving the rest as is."""
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    try:
        with open(doc_path) as f:
            doc = f.read()
    except FileNotFoundError:
        doc = "# Benchmarks\n"
    block = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in doc and end in doc:
        head, rest = doc.split(begin, 1)
        doc = head + block + rest.split(end, 1)[1]
    else:
        doc = doc.rstrip() + "\n\n" + block + "\n"
    with open(doc_path, "w") as f:
        f.write(doc)

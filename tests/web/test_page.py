"""The static page: served by the app itself, no key needed for the shell, nothing that points off the origin."""

from __future__ import annotations

import re
from importlib import resources

import pytest

from tests.web.conftest import Page
from utm.web.routes import CSP

STATIC = resources.files("utm.web") / "static"


def _files() -> list[str]:
    out = []

    def walk(node: resources.abc.Traversable, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir():
                walk(child, f"{prefix}{child.name}/")
            else:
                out.append(f"{prefix}{child.name}")

    walk(STATIC, "")
    return sorted(out)


def test_index_is_served_with_a_same_origin_policy(page: Page) -> None:
    r = page.client.get("/")
    assert r.status_code == 200 and r.headers["content-type"] == "text/html; charset=utf-8"
    assert r.headers["content-security-policy"] == CSP and "connect-src 'self'" in CSP
    assert r.headers["x-content-type-options"] == "nosniff"
    assert '<script type="module" src="/ui/js/main.js">' in r.text
    again = page.client.get("/", headers={"If-None-Match": r.headers["etag"]})
    assert again.status_code == 304 and again.content == b""


@pytest.mark.parametrize("name", _files())
def test_every_static_file_is_served_and_refers_only_to_this_origin(page: Page, name: str) -> None:
    r = page.client.get(f"/ui/{name}")
    assert r.status_code == 200
    if name.endswith(".js"):
        assert r.headers["content-type"] == "text/javascript; charset=utf-8"
    text = r.text
    # no absolute URL, no protocol-relative URL, no @import of a remote sheet: nothing leaves the origin
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.IGNORECASE), name
    for ref in re.findall(r"""(?:src|href)=["']([^"']+)["']""", text) + re.findall(
        r"""from\s+["']([^"']+)["']""", text
    ):
        assert ref.startswith(("/ui/", "./", "data:")), (name, ref)


def test_module_imports_resolve_to_served_files(page: Page) -> None:
    for name in _files():
        if name.endswith(".js"):
            for ref in re.findall(r"""from\s+["']\./([^"']+)["']""", (STATIC / name).read_text()):
                assert page.client.get(f"/ui/js/{ref}").status_code == 200, (name, ref)


@pytest.mark.parametrize("path", ["/ui/nope.js", "/ui/../routes.py", "/ui/%2e%2e/routes.py", "/ui/js/../../access.py"])
def test_unknown_or_outside_files_are_404(page: Page, path: str) -> None:
    r = page.client.get(path)
    assert r.status_code == 404
    assert "import" not in r.text  # never a Python source

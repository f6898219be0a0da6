"""After sign-in a browser goes back only to a path on this site (issue 22, defect 3)."""

from __future__ import annotations

import pytest

from app.auth.redirects import login_url, safe_next

# What browsers read as another site: the probe's three forms first.
LEAVING = [
    "/\t/evil.example/",
    "/\n/evil.example/",
    "/\r\\evil.example/",
    "//evil.example",
    "/\\evil.example",
    "\\\\evil.example",
    " //evil.example",
    "\x00//evil.example",
    "https://evil.example/",
    "javascript:alert(1)",
    "evil.example",
    "",
    None,
]


@pytest.mark.parametrize("value", LEAVING)
def test_a_next_that_leaves_the_site_becomes_home(value):
    assert safe_next(value) == "/", repr(value)
    assert login_url(value) == "/login", repr(value)


@pytest.mark.parametrize(
    ("value", "path"),
    [
        ("/", "/"),
        ("/vehicles/3", "/vehicles/3"),
        ("/drives/7?wheel=FL#plot", "/drives/7?wheel=FL#plot"),
        ("/vehicles/\t3", "/vehicles/3"),  # as the browser reads it
        ("/compare?q=a//b", "/compare?q=a//b"),
    ],
)
def test_a_path_on_this_site_is_kept_as_the_browser_reads_it(value, path):
    assert safe_next(value) == path

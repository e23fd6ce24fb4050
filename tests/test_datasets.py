"""Data folders, file lookup and verified downloads, against a local HTTP server (no network)."""

from __future__ import annotations

import http.server
import io
import os
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import DATA, data_file

from mapf_env import datasets
from mapf_env.errors import DatasetError
from mapf_env.maps import format_scenario, load_map, load_scenario
from mapf_env.maps.scenarios import generate

WAREHOUSE = "warehouse-10-20-10-2-1"
SMALL = "empty-8-8"


# ---------------------------------------------------------------------------------------------
# a local server that serves whatever bytes a test puts in `routes`
# ---------------------------------------------------------------------------------------------
class _Server:
    def __init__(self) -> None:
        self.routes: dict[str, bytes | int] = {}
        self.requests: list[str] = []
        routes, requests = self.routes, self.requests

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - http.server's naming
                requests.append(self.path)
                body = routes.get(self.path, 404)
                if isinstance(body, int):
                    self.send_error(body)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "application/zip")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02},
                                       daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/mapf"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def server() -> Iterator[_Server]:
    srv = _Server()
    try:
        yield srv
    finally:
        srv.close()


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buffer.getvalue()


def _official_members(name: str) -> dict[str, dict[str, bytes]]:
    """Archive members as the benchmark page ships them, built from the shared copies."""
    data_file("maps", f"{name}.map")  # skips without the data folder
    archives = {"map": {f"{name}.map": (DATA / "maps" / f"{name}.map").read_bytes()}}
    for kind in ("even", "random"):
        archives[kind] = {f"scen-{kind}/{p.name}": p.read_bytes()
                          for p in sorted((DATA / f"scen-{kind}").glob(f"{name}-{kind}-*.scen"))}
    return archives


def _serve(server: _Server, name: str, archives: dict[str, dict[str, bytes]]) -> None:
    suffix = {"map": ".map.zip", "even": ".map-scen-even.zip", "random": ".map-scen-random.zip"}
    for kind, members in archives.items():
        server.routes[f"/mapf/{name}{suffix[kind]}"] = _zip(members)


def _files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


# ---------------------------------------------------------------------------------------------
# data folders and lookup
# ---------------------------------------------------------------------------------------------
def test_data_dirs_from_environment(monkeypatch, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    monkeypatch.setenv("MAPF_ENV_DATA", f"{a}{os.pathsep}{b}")
    assert datasets.data_dirs() == [a, b]


def test_data_dirs_fall_back_to_user_cache(monkeypatch):
    monkeypatch.delenv("MAPF_ENV_DATA", raising=False)
    dirs = datasets.data_dirs()
    assert dirs[0] == datasets.cache_dir() and "mapf_env" in str(dirs[0])
    # a source checkout with ../shared/movingai beside it also finds the benchmark there
    checkout = datasets.checkout_data_dir()
    assert dirs[1:] == ([checkout] if checkout is not None else [])


def test_cache_dir_without_platformdirs(monkeypatch, tmp_path):
    import builtins

    real_import = builtins.__import__

    def no_platformdirs(name, *args, **kwargs):
        if name == "platformdirs":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_platformdirs)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert datasets.cache_dir() == tmp_path / "mapf_env"


def test_find_file_searches_layout(monkeypatch, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    (first / "maps").mkdir(parents=True)
    (second / "scen-random").mkdir(parents=True)
    (second / "unpacked").mkdir()
    (first / "maps" / "m.map").write_text("x")
    (second / "scen-random" / "m-random-1.scen").write_text("x")
    (second / "unpacked" / "other.map").write_text("x")
    (second / "top.map").write_text("x")
    (second / "maps").mkdir()
    (second / "maps" / "m.map").write_text("shadowed")
    monkeypatch.setenv("MAPF_ENV_DATA", f"{first}{os.pathsep}{second}")
    assert datasets.find_file("m.map") == first / "maps" / "m.map"
    assert datasets.find_file("m-random-1.scen") == second / "scen-random" / "m-random-1.scen"
    assert datasets.find_file("other.map") == second / "unpacked" / "other.map"
    assert datasets.find_file("top.map") == second / "top.map"
    assert datasets.find_file("missing.map") is None


def test_shared_folder_is_found_by_name():
    assert datasets.find_file(f"{WAREHOUSE}.map") == data_file("maps", f"{WAREHOUSE}.map")
    scen = datasets.find_file(f"{WAREHOUSE}-even-1.scen")
    assert scen == data_file("scen-even", f"{WAREHOUSE}-even-1.scen")


def test_known_sums_cover_the_shared_files():
    sums = datasets.known_sums()
    assert len(sums) == 81
    shipped = data_file("SHA256SUMS").read_text().split("\n")
    for line in filter(None, shipped):
        digest, rel = line.split()
        assert sums[rel] == digest


def test_archive_urls_and_names():
    urls = datasets.archive_urls(WAREHOUSE)
    assert urls == {
        "map": f"https://movingai.com/benchmarks/mapf/{WAREHOUSE}.map.zip",
        "even": f"https://movingai.com/benchmarks/mapf/{WAREHOUSE}.map-scen-even.zip",
        "random": f"https://movingai.com/benchmarks/mapf/{WAREHOUSE}.map-scen-random.zip",
    }
    assert datasets.archive_urls(f"{WAREHOUSE}-even-3.scen", "http://h/x/", ["random"]) == {
        "map": f"http://h/x/{WAREHOUSE}.map.zip",
        "random": f"http://h/x/{WAREHOUSE}.map-scen-random.zip"}
    for bad in ("../etc/passwd", "a/b", "", "x y", "warehouse..map"):
        with pytest.raises(DatasetError, match="benchmark map name"):
            datasets.benchmark_map_name(bad)
    with pytest.raises(DatasetError, match="scenario kinds"):
        datasets.archive_urls(WAREHOUSE, kinds=["uneven"])


# ---------------------------------------------------------------------------------------------
# fetch
# ---------------------------------------------------------------------------------------------
def test_fetch_installs_verified_files(server, tmp_path, monkeypatch):
    archives = _official_members(WAREHOUSE)
    _serve(server, WAREHOUSE, archives)
    dest = tmp_path / "cache"
    paths = datasets.fetch(WAREHOUSE, dest=dest, base_url=server.url)
    expected = [f"maps/{WAREHOUSE}.map"] + [f"scen-even/{WAREHOUSE}-even-{k}.scen"
                                             for k in range(1, 6)] + \
               [f"scen-random/{WAREHOUSE}-random-{k}.scen" for k in range(1, 6)]
    assert sorted(paths) == sorted(expected)
    for rel, path in paths.items():
        assert path == dest / rel
        assert path.read_bytes() == (DATA / rel).read_bytes()
    assert not [p for p in dest.iterdir() if p.name.startswith(".download-")]
    # a bare name now resolves through the cache folder
    monkeypatch.setenv("MAPF_ENV_DATA", str(dest))
    grid = load_map(WAREHOUSE)
    assert load_scenario(f"{WAREHOUSE}-even-2").instance(grid, num_agents=5).num_agents == 5


def test_fetch_is_served_from_cache_until_forced(server, tmp_path):
    _serve(server, SMALL, _official_members(SMALL))
    dest = tmp_path / "cache"
    first = datasets.fetch(SMALL, dest=dest, base_url=server.url)
    assert len(server.requests) == 3
    again = datasets.fetch(SMALL, dest=dest, base_url=server.url)
    assert again == first and len(server.requests) == 3
    only_even = datasets.fetch(SMALL, dest=dest, base_url=server.url, kinds=["even"])
    assert sorted(only_even) == sorted(r for r in first if not r.startswith("scen-random"))
    assert len(server.requests) == 3
    datasets.fetch(SMALL, dest=dest, base_url=server.url, force=True)
    assert len(server.requests) == 6
    (dest / f"maps/{SMALL}.map").write_text("tampered")  # a damaged cache is fetched again
    datasets.fetch(SMALL, dest=dest, base_url=server.url)
    assert len(server.requests) == 9
    assert (dest / f"maps/{SMALL}.map").read_bytes() == (DATA / f"maps/{SMALL}.map").read_bytes()


def test_fetch_validates_files_without_known_sums(server, tmp_path):
    """A scenario the package has no checksum for is accepted when the loaders accept it."""
    archives = _official_members(SMALL)
    grid = load_map(DATA / "maps" / f"{SMALL}.map")
    extra = format_scenario(generate(grid, 12, kind="even", seed=1)).encode()
    archives["even"][f"scen-even/{SMALL}-even-26.scen"] = extra
    archives["even"]["README.txt"] = b"ignored"
    archives["even"]["scen-even/other-map-even-1.scen"] = b"ignored too"
    _serve(server, SMALL, archives)
    paths = datasets.fetch(SMALL, dest=tmp_path, base_url=server.url, kinds=["even"])
    assert paths[f"scen-even/{SMALL}-even-26.scen"].read_bytes() == extra
    assert not (tmp_path / "README.txt").exists()
    assert len(paths) == 5  # map + even-1..3 + even-26


def _refused(server, tmp_path, archives, match: str, name: str = SMALL) -> None:
    _serve(server, name, archives)
    dest = tmp_path / "cache"
    with pytest.raises(DatasetError, match=match):
        datasets.fetch(name, dest=dest, base_url=server.url)
    assert _files_under(dest) == []  # nothing installed, no temporary leftovers
    assert [p.name for p in dest.iterdir()] == []


def test_corrupted_map_is_refused(server, tmp_path):
    archives = _official_members(WAREHOUSE)
    member = f"{WAREHOUSE}.map"
    data = bytearray(archives["map"][member])
    data[-3] = ord(".") if data[-3] == ord("T") else ord("T")  # one flipped cell
    archives["map"][member] = bytes(data)
    _refused(server, tmp_path, archives, f"SHA-256 .* for maps/{WAREHOUSE}.map", name=WAREHOUSE)


def test_corrupted_known_scenario_is_refused(server, tmp_path):
    archives = _official_members(SMALL)
    rel = f"scen-random/{SMALL}-random-2.scen"
    archives["random"][rel] = archives["random"][rel].replace(b"\t", b" ", 3)
    _refused(server, tmp_path, archives, f"SHA-256 .* for {rel}")


def test_invalid_unknown_scenario_is_refused(server, tmp_path):
    archives = _official_members(SMALL)
    archives["even"][f"scen-even/{SMALL}-even-9.scen"] = (
        b"version 1\n0\tempty-8-8.map\t8\t8\t0\t0\t9\t0\t9.0\n")
    _refused(server, tmp_path, archives, r"even-9.scen .*line 2: expected the goal inside")


def test_scenario_for_another_map_size_is_refused(server, tmp_path):
    archives = _official_members(SMALL)
    archives["even"][f"scen-even/{SMALL}-even-9.scen"] = (
        b"version 1\n0\tempty-8-8.map\t9\t9\t0\t0\t1\t0\t1.00000000\n")
    _refused(server, tmp_path, archives, "expected the map size")


def test_truncated_archive_is_refused(server, tmp_path):
    archives = _official_members(SMALL)
    _serve(server, SMALL, archives)
    path = f"/mapf/{SMALL}.map-scen-random.zip"
    server.routes[path] = server.routes[path][: len(server.routes[path]) // 2]
    dest = tmp_path / "cache"
    with pytest.raises(DatasetError, match="valid zip archive"):
        datasets.fetch(SMALL, dest=dest, base_url=server.url)
    assert _files_under(dest) == []


def test_crc_mismatch_is_refused(server, tmp_path):
    """Bytes changed inside the stored (uncompressed) member: the zip's own CRC catches it."""
    buffer = io.BytesIO()
    data = (DATA / "maps" / f"{SMALL}.map").read_bytes()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr(f"{SMALL}.map", data)
    raw = bytearray(buffer.getvalue())
    at = raw.index(data) + len(data) - 2
    raw[at] = ord("@")
    archives = _official_members(SMALL)
    _serve(server, SMALL, archives)
    server.routes[f"/mapf/{SMALL}.map.zip"] = bytes(raw)
    with pytest.raises(DatasetError, match="corrupted"):
        datasets.fetch(SMALL, dest=tmp_path / "c", base_url=server.url)
    assert _files_under(tmp_path / "c") == []


def test_missing_archive_and_missing_member(server, tmp_path):
    archives = _official_members(SMALL)
    del archives["random"]
    _refused(server, tmp_path, archives, r"HTTP 200 .*map-scen-random.zip, found 404")
    server.routes.clear()
    archives = _official_members(SMALL)
    archives["map"] = {"some-other.map": archives["map"][f"{SMALL}.map"]}
    _refused(server, tmp_path, archives, f"expected {SMALL}.map in .*, found none")


def test_member_paths_never_escape(server, tmp_path):
    archives = _official_members(SMALL)
    archives["map"] = {f"../../{SMALL}.map": archives["map"][f"{SMALL}.map"]}
    _serve(server, SMALL, archives)
    dest = tmp_path / "deep" / "cache"
    paths = datasets.fetch(SMALL, dest=dest, base_url=server.url)
    assert paths[f"maps/{SMALL}.map"] == dest / "maps" / f"{SMALL}.map"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep"]
    assert sorted(p.name for p in (tmp_path / "deep").iterdir()) == ["cache"]


def test_unreachable_server(tmp_path):
    with pytest.raises(DatasetError, match="expected to download"):
        datasets.fetch(SMALL, dest=tmp_path, base_url="http://127.0.0.1:9/none", timeout=5)
    assert _files_under(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
def test_download_command(server, tmp_path, capsys):
    _serve(server, SMALL, _official_members(SMALL))
    dest = tmp_path / "cli"
    code = datasets.download_command([SMALL, "--dest", str(dest), "--base-url", server.url,
                                      "--kind", "even"])
    assert code == 0
    assert f"{SMALL}: 4 files in {dest}" in capsys.readouterr().out
    assert (dest / "scen-even" / f"{SMALL}-even-3.scen").is_file()
    assert not (dest / "scen-random").exists()
    code = datasets.download_command(["den520d", "--dest", str(dest), "--base-url", server.url])
    assert code == 1
    assert "404" in capsys.readouterr().err


def test_add_subparser_registers_download(server, tmp_path):
    import argparse

    parser = argparse.ArgumentParser(prog="mapf-env")
    datasets.add_subparser(parser.add_subparsers(dest="command"))
    _serve(server, SMALL, _official_members(SMALL))
    args = parser.parse_args(["download", SMALL, "--dest", str(tmp_path), "--base-url",
                              server.url, "-q"])
    assert args.func(args) == 0
    assert (tmp_path / "maps" / f"{SMALL}.map").is_file()

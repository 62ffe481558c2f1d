"""A stand-in for the Hugging Face hub at the HTTP boundary.

huggingface_hub sends every request through one httpx client; ``install`` swaps in a client whose
transport answers the few endpoints an upload uses (create repo, preupload, commit) and records
every committed file. Anything else gets a 404, so an unexpected call fails loudly.

Run as a script, it executes ``lerobot-train`` with the fake hub in place and writes what was
pushed to ``--capture`` as JSON: ``{"files": {repo_id: {path: base64}}, "requests": [...]}``.
"""

from __future__ import annotations

import base64
import json
import re
import sys
from pathlib import Path

import httpx


class FakeHub:
    def __init__(self):
        self.files: dict[str, dict[str, str]] = {}
        self.requests: list[str] = []

    def handle(self, request: httpx.Request) -> httpx.Response:
        path = request.url.path
        self.requests.append(f"{request.method} {path}")
        if request.method == "POST" and path == "/api/repos/create":
            body = json.loads(request.content)
            repo_id = f"{body['organization']}/{body['name']}" if body.get("organization") else body["name"]
            return httpx.Response(200, json={"url": f"https://huggingface.co/{repo_id}", "name": repo_id})
        if request.method == "POST" and path == "/api/validate-yaml":
            return self._validate_card(json.loads(request.content)["content"])
        match = re.fullmatch(r"/api/models/(.+)/preupload/([^/]+)", path)
        if request.method == "POST" and match:
            files = json.loads(request.content)["files"]
            return httpx.Response(
                200,
                json={
                    "files": [
                        {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False, "oid": None}
                        for f in files
                    ]
                },
            )
        match = re.fullmatch(r"/api/models/(.+)/commit/([^/]+)", path)
        if request.method == "POST" and match:
            repo_id = match.group(1)
            for line in request.content.decode().splitlines():
                item = json.loads(line)
                if item["key"] == "file":
                    self.files.setdefault(repo_id, {})[item["value"]["path"]] = item["value"]["content"]
                elif item["key"] != "header":
                    return httpx.Response(400, json={"error": f"unexpected commit item {item['key']}"})
            return httpx.Response(
                200,
                json={
                    "commitUrl": f"https://huggingface.co/{repo_id}/commit/0123abcd",
                    "commitOid": "0123abcd" * 5,
                    "success": True,
                },
            )
        return httpx.Response(404, json={"error": f"fake hub has no {request.method} {path}"})

    @staticmethod
    def _validate_card(content: str) -> httpx.Response:
        """The hub rejects a README whose YAML front matter does not parse to a mapping."""
        import yaml

        match = re.match(r"^---\n(.*?)\n---\n", content, flags=re.S)
        try:
            metadata = yaml.safe_load(match.group(1)) if match else None
        except yaml.YAMLError as error:
            return httpx.Response(400, json={"errors": [{"message": str(error)}]})
        if not isinstance(metadata, dict):
            return httpx.Response(400, json={"errors": [{"message": "no YAML metadata block"}]})
        return httpx.Response(200, json={"errors": [], "warnings": []})

    def install(self) -> None:
        from huggingface_hub import set_client_factory

        set_client_factory(lambda: httpx.Client(transport=httpx.MockTransport(self.handle)))

    def write_snapshot(self, cache_dir: Path, repo_id: str, revision: str = "0123abcd" * 5) -> Path:
        """Lay the pushed files out as huggingface_hub's cache holds a downloaded snapshot."""
        repo_dir = cache_dir / f"models--{repo_id.replace('/', '--')}"
        snapshot = repo_dir / "snapshots" / revision
        for path, content in self.files[repo_id].items():
            target = snapshot / path
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(base64.b64decode(content))
        (repo_dir / "refs").mkdir(parents=True, exist_ok=True)
        (repo_dir / "refs" / "main").write_text(revision)
        return snapshot


def main() -> None:
    capture = Path(sys.argv[sys.argv.index("--capture") + 1])
    argv = [a for i, a in enumerate(sys.argv) if a != "--capture" and sys.argv[i - 1] != "--capture"]
    hub = FakeHub()
    hub.install()
    from lerobot.scripts import lerobot_train

    sys.argv = ["lerobot-train", *argv[1:]]
    try:
        lerobot_train.main()
    finally:
        capture.write_text(json.dumps({"files": hub.files, "requests": hub.requests}))


if __name__ == "__main__":
    main()

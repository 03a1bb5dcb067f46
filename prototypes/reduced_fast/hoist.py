"""Source transform: in every top-level function, the fields of the namedtuple arguments
``tr``, ``w``, ``fm`` read once into locals at the top (``tr.act`` -> ``tr_act``).

Why: numba increments and decrements an array's reference count (an atomic operation)
every time a namedtuple field is taken; inside loops that is per access. perf on the
prototype's RK4 loop put ~half the JIT time on the two atomic instructions of NRT's
incref/decref. Taking each field once per call removes them from the loops."""
import re

_NAMES = ("tr", "w", "fm")


def hoist(src: str) -> str:
    lines = src.split("\n")
    out = []
    i = 0
    while i < len(lines):
        ln = lines[i]
        m = re.match(r"^def (\w+)\((.*)", ln)
        if not m:
            out.append(ln)
            i += 1
            continue
        # the whole signature
        sig = [ln]
        while not sig[-1].rstrip().endswith(":"):
            i += 1
            sig.append(lines[i])
        i += 1
        params = re.findall(r"\b(\w+)\b", " ".join(sig)[len("def "):])
        args = [n for n in _NAMES if n in params]
        body = []
        while i < len(lines) and (lines[i].startswith(" ") or lines[i] == ""):
            body.append(lines[i])
            i += 1
        # trailing blank lines belong to the module
        tail = []
        while body and body[-1] == "":
            tail.insert(0, body.pop())
        # docstring end
        k = 0
        if body and body[0].strip().startswith('"""'):
            if body[0].strip().count('"""') >= 2 and len(body[0].strip()) > 3:
                k = 1
            else:
                k = 1
                while '"""' not in body[k]:
                    k += 1
                k += 1
        text = "\n".join(body[k:])
        fields = {}
        for a in args:
            for f in re.findall(rf"(?<![\w.]){a}\.(\w+)", text):
                fields[(a, f)] = f"{a}_{f}"
            text = re.sub(rf"(?<![\w.]){a}\.(\w+)", lambda mm, a=a: f"{a}_{mm.group(1)}", text)
        pre = [f"    {v} = {a}.{f}" for (a, f), v in fields.items()]
        out += sig + body[:k] + pre + (text.split("\n") if text else []) + tail
    return "\n".join(out)

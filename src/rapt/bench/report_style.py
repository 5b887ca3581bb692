"""The style sheet of ``report.html`` (inlined into the page, so the file opens offline)."""

STYLE = """body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em}
td,th{padding:2px 8px}th{text-align:left;border-bottom:1px solid #999}td.r{text-align:right;white-space:nowrap}
td.l{text-align:left}table{border-collapse:collapse;font-size:14px}tr:nth-child(even){background:#f3f3f3}
tr.group td{border-top:1px solid #bbb}.scroll{overflow-x:auto}figure{margin:1.5em 0}
figure img{max-width:100%}figcaption{font-size:13px;color:#444}p.missing{color:#a00}"""

#!/usr/bin/env python3
"""The twin as a client gets it, against the sim's truth, from MCAP logs of
`shoal test ... --mcap DIR` (fish 1): each state on `twin/confirmed` as it
arrived (the log time: what `twin` carried before the now-cast) against the
truth at that moment, and each now-cast on `twin` against the truth at the
moment it states (`moment.at_s`). Needs `pip install mcap`.

    shoal test scenarios/twin_now.toml --seed 1 --mcap /tmp/mc
    python3 scripts/twin_now_vs_truth.py /tmp/mc/*.mcap
"""
from mcap.reader import make_reader
import json,bisect,sys
def w(a): return (a+180)%360-180
for path in sys.argv[1:]:
    tr=[]; conf=[]; nc=[]
    with open(path,'rb') as f:
        for sch,ch,m in make_reader(f).iter_messages():
            t=ch.topic
            if t.endswith('/sim/truth'): tr.append(json.loads(m.data))
            elif t.endswith('/1/twin/confirmed'): conf.append((m.log_time/1e9, json.loads(m.data)))
            elif t.endswith('/1/twin'): nc.append(json.loads(m.data))
    T=[d['t_s'] for d in tr]
    def at(t):
        i=bisect.bisect_left(T,t)
        if i<=0 or i>=len(T): return None
        a,b=tr[i-1],tr[i]; f=(t-a['t_s'])/(b['t_s']-a['t_s'])
        return (a['x_m']+f*(b['x_m']-a['x_m']), a['y_m']+f*(b['y_m']-a['y_m']), a['heading_deg']+f*w(b['heading_deg']-a['heading_deg']))
    def score(pairs):
        p=[];h=[]
        for t,d in pairs:
            x=at(t)
            if x is None: continue
            p.append(((d['x_m']-x[0])**2+(d['y_m']-x[1])**2)**.5); h.append(abs(w(d['heading_deg']-x[2])))
        p.sort();h.sort(); q=lambda v,f: v[int(f*(len(v)-1))]
        return 'n=%d pos p50 %.1f p95 %.1f mm, heading p50 %.1f p95 %.1f deg'%(len(p),q(p,.5)*1e3,q(p,.95)*1e3,q(h,.5),q(h,.95))
    print(path)
    print('  before (confirmed, as arrived):', score(conf))
    print('  now-casts at their moment:    ', score([(d['moment']['at_s'],d) for d in nc if d.get('moment')]))

"""The growth monitor of the self-tuning critic re-implemented in Python: false trips on |x| of an AR(1)
loop driven by unit noise (50 000 steps), and the step of the first trip on geometric growth x <- q x.

    python benchmarks/self_tuning_growth.py
"""
import numpy as np, math
def trips(norms, gs, growth, c=1-1/30):
    ln = 2*math.log(norms[0]); el=ln; em=ln; up=0; base=0; t=0; first=None
    for i,v in enumerate(norms[1:]):
        e2=max(v*v,1e-300)
        prev=ln; ln=math.log(0.5*math.exp(prev)+0.5*e2)
        if ln>prev:
            if up==0: base=prev
            up+=1
            rise=ln-max(base,el)
            fast=math.log(e2)-em>4*math.log(growth)
            if (up>=gs and rise>2*math.log(growth)) or fast:
                t+=1; up=0; first = i+1 if first is None else first
        else:
            up=0
        em=math.log(c*math.exp(em)+(1-c)*e2)
        if up==0: el=math.log(c*math.exp(el)+(1-c)*e2)
    return t, first
rng=np.random.default_rng(0)
for a in (0.5,0.9,0.97,0.99):
    x=0; n=[]
    for _ in range(50000):
        x=a*x+rng.standard_normal(); n.append(abs(x)+1e-3)
    print(a, [(gs,g,trips(n,gs,g)[0]) for gs in (3,5) for g in (3,4)])
for a in (1.05,1.1, 1.3,1.5, -1.3):
    x=1.0; n=[]
    for _ in range(300):
        x=a*x+0.1*rng.standard_normal(); n.append(abs(x)+1e-3)
    print(a, [(gs,g,trips(n,gs,g)[1]) for gs in (3,5) for g in (3,4)])
